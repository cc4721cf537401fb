"""PettingZoo environments over the daemon, versioned in PettingZoo's style:
``online_v0.parallel_env(...)`` (obstacles act together) and ``offline_v0.env(...)``
(obstacles take turns)."""
