"""``--obstacle auto`` and ``--obstacles auto:N``: claiming the obstacles of a world that no
worker serves and no other claimant holds, for replicas started anywhere (see
:mod:`envopt.decentralized.worker`)."""

import sys
import time
from typing import TYPE_CHECKING, TextIO

import numpy as np
import zenoh

from ..errors import EnvOptError
from ..protocol import claim_token, worker_token

if TYPE_CHECKING:
    from ..client import Client


def _indices(session: zenoh.Session, key: str, position: int) -> list[tuple[int, str]]:
    """(obstacle, rest) of the liveliness tokens matching ``key``: the obstacle index at
    ``position`` of the key's chunks, the chunk after it (a claimant's zid) as ``rest``."""
    out = []
    for r in session.liveliness().get(key, timeout=2.0):
        if r.ok is None:
            continue
        chunks = str(r.ok.key_expr).split("/")
        try:
            out.append((int(chunks[position]), chunks[position + 1] if len(chunks) > position + 1 else ""))
        except (ValueError, IndexError):
            continue
    return out


def claim_obstacle(
    endpoint: str, namespace: str, world: str, timeout: float = 120.0, log: TextIO = sys.stderr, zenoh_config: str | None = None
) -> "tuple[int, Client]":
    """``--obstacle auto``: waits for ``world``, then claims the lowest obstacle that no worker
    serves and no other claimant holds; returns ``(obstacle, client)``. The claim is a
    liveliness token ``envopt/<ns>/<world>/claim/<j>/<zid>`` of the returned client's session,
    held until that client is closed; when several claim the same obstacle at once, the lowest
    zid keeps it and the others try the next one. Raises ``TimeoutError`` when the world does
    not appear, or has no free obstacle, within ``timeout`` seconds."""
    from ..client import Client

    deadline = time.monotonic() + timeout
    client = Client(endpoint, namespace, connect_timeout=timeout, zenoh_config=zenoh_config, owner=False)
    try:
        while True:
            try:
                obstacles = int(client.spec(world)["obstacles"])
                break
            except EnvOptError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"world {world!r} did not appear within {timeout} s") from None
                time.sleep(0.2)
        session = client.open_session
        zid = str(session.zid())
        rng = np.random.default_rng()
        while True:
            served = {j for j, _ in _indices(session, worker_token(namespace, world, "*"), 4)}
            held = {j for j, z in _indices(session, claim_token(namespace, world, "*", "*"), 4) if z != zid}
            free = [j for j in range(obstacles) if j not in served | held]
            if free:
                j = free[0]
                token = session.liveliness().declare_token(claim_token(namespace, world, j, zid))
                time.sleep(0.3)  # long enough for a rival's claim of the same obstacle to be seen
                rivals = sorted(z for k, z in _indices(session, claim_token(namespace, world, j, "*"), 4) if k == j)
                if rivals and rivals[0] == zid:
                    client.hold(token)  # the claim lives as long as the client
                    print(f"envopt.worker[{world}/auto]: claimed obstacle {j} of {obstacles}", file=log, flush=True)
                    return j, client
                token.undeclare()
                time.sleep(float(rng.uniform(0.05, 0.3)))
                continue
            if time.monotonic() > deadline:
                raise TimeoutError(f"world {world!r}: all {obstacles} obstacles are served or claimed")
            time.sleep(0.5)
    except BaseException:
        client.close()
        raise


def claim_obstacles(
    count: int, endpoint: str, namespace: str, world: str, timeout: float = 120.0, log: TextIO = sys.stderr, zenoh_config: str | None = None
) -> "tuple[list[int], list[Client]]":
    """``count`` claims by :func:`claim_obstacle`, one after the other (each client's claim is
    seen by the next, so they are distinct): the obstacles, ascending, and the clients that hold
    their claims (close them when the worker's own tokens are up, or on exit)."""
    if count < 1:
        raise ValueError(f"auto:{count}: claim at least one obstacle")
    got: list[tuple[int, Client]] = []
    try:
        for _ in range(count):
            got.append(claim_obstacle(endpoint, namespace, world, timeout, log, zenoh_config))
    except BaseException:
        for _, c in got:
            c.close()
        raise
    got.sort(key=lambda x: x[0])
    return [j for j, _ in got], [c for _, c in got]
