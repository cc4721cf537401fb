"""Decentralized rollouts: a process per obstacle, or per host of obstacles; numpy and zenoh only
(no torch).

- ``worker``: :class:`~envopt.decentralized.worker.Worker`, one obstacle's policy file, or many
  obstacles' in one process (a host, one batched forward per step): observations in, actions
  out, message passing for K > 1.
- ``worker_cli``: its command line, ``python -m envopt.worker`` (``--obstacle J``,
  ``--obstacles 0-99``).
- ``claim``: ``--obstacle auto`` and ``--obstacles auto:N``, claims of the obstacles nobody serves.
- ``mailbox``: the neighbours' messages of a communication round, by round and sender.
- ``faults``: injected faults (dropped and delayed actions), for measuring what they do.
- ``launcher``: :class:`~envopt.decentralized.launcher.Launcher` (a world and its workers,
  episode by episode) and the centralized reference, used by ``rollout`` and ``sweep``.
- ``rollout``: ``python -m envopt.rollout``, one rollout, or the sweep with ``--sweep``.
- ``sweep``: the same trials under each realtime period and each injected fault.

``envopt/worker.py``, ``rollout.py`` and ``sweep.py`` at the package's top level are aliases
that keep the commands and the names callers import from there.
"""
