"""Learning: the torch models, PPO training, evaluation and the experiments built on them.

**Needs the ``torch`` extra** (torch, tensordict, torchrl, matplotlib, tqdm):
``pip install "envopt-zenoh[torch]"``. Importing this package imports nothing. ``models`` and
``train`` import torch when they are imported; ``config``, ``checkpoint``, ``evaluate``,
``export`` and ``energy`` where they use it (``evaluate`` of policy files, ``--policy``, not at all); ``report`` and ``seeds`` read results only, but
belong to the experiments.

- ``models``: the GNN actor and critic (online) and the CNN designer (offline), plain torch.
- ``config``: the training settings, their defaults, TOML and command-line overrides.
- ``checkpoint``: reading a training checkpoint, the networks of its settings, its actor as a
  policy file's weights.
- ``train``: PPO training (``python -m envopt.train``), checkpoints.
- ``evaluate``: the paper's evaluation protocol, tables and figures (``python -m envopt.evaluate``).
- ``export``: a checkpoint's online actor to a torch-free ``.npz`` (``python -m envopt.export``).
- ``report``: the demo's ``REPORT.md`` from a run and an evaluation (``python -m envopt.report``).
- ``energy``: the energy-saving sweep, one policy per speed-penalty weight (``python -m envopt.energy``).
- ``seeds``: the spread of a result over training seeds (``python -m envopt.seeds``).

The commands keep their short names: ``envopt/train.py`` and the others at the package's top
level are aliases that re-export these modules' public names.
"""
