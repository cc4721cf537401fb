"""PettingZoo environments over the daemon, versioned in PettingZoo's style:
``online_v0.parallel_env(...)`` (obstacles act together) and ``offline_v0.env(...)``
(obstacles take turns)."""

# The key of envopt's per-episode summary in an agent's info at the episode's end (SPL,
# PCTSpeed, success, travel, collisions, seed, steps). Not "episode": Gymnasium's and SB3's
# monitors put their own {"r", "l", "t"} there.
EPISODE_INFO = "envopt_episode"
