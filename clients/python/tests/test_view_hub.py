"""The live view's hub (envopt.view.Hub) alone, with zenoh's samples stood in for by plain
objects: what the page is told when the daemon goes, a page that stops reading, and the worlds
that leave. The page and the daemon together are tested in tests/test_view.py."""

import json
from types import SimpleNamespace

import numpy as np
import zenoh

from envopt import protocol as P
from envopt import view as V


def sample(key: str, frame: P.Frame | None = None, kind=zenoh.SampleKind.PUT):
    payload = SimpleNamespace(to_bytes=lambda: P.encode(frame) if frame else b"")
    return SimpleNamespace(key_expr=key, payload=payload, kind=kind)


def messages(q) -> list[dict]:
    out = []
    while not q.empty():
        item = q.get_nowait()
        out.append(None if item is None else json.loads(item.decode().removeprefix("data: ")))
    return out


def test_the_page_is_told_when_the_daemon_goes_and_comes_back():
    hub = V.Hub("default", "tcp/127.0.0.1:1")
    q, first = hub.subscribe()
    hub.on_daemon(sample("@/envopt/default/daemon"))
    hub.tick()
    hub.on_daemon(sample("@/envopt/default/daemon", kind=zenoh.SampleKind.DELETE))
    hub.tick()
    hub.tick()  # nothing changed: nothing sent
    hub.on_daemon(sample("@/envopt/default/daemon"))
    hub.tick()
    assert [m["daemon"] for m in messages(q)] == [True, False, True]


def test_a_page_that_stops_reading_is_dropped_and_the_others_go_on():
    hub = V.Hub("default", "tcp/127.0.0.1:1")
    slow, _ = hub.subscribe()
    for k in range(V.MAX_BACKLOG + 2):  # the page holds MAX_BACKLOG + 1 unread: dropped at the next
        hub._send(b"data: {}\n\n")
        if k == V.MAX_BACKLOG - 1:
            fast, _ = hub.subscribe()
    assert slow not in hub._clients and fast in hub._clients
    assert list(slow.queue) == [None], "the slow page's queue is cleared and told to end"
    assert fast.qsize() == 2


def test_a_world_seen_only_through_its_episode_summary_leaves_with_the_listing():
    hub = V.Hub("default", "tcp/127.0.0.1:1")
    done = P.Frame("w9", 3, 40, {"kind": "episode", "summary": {"spl": 0.5, "steps": 40}})
    hub.on_episode(sample("envopt/default/w9/episode", done))
    hub.tick()
    assert [e["world"] for e in hub.snapshot()["episodes"]] == ["w9"]
    hub.set_listing([])  # the daemon no longer lists it, and it never streamed a state
    assert hub.snapshot()["episodes"] == [] and hub._spl == {}


def test_states_become_worlds_with_trails_and_closed_worlds_are_removed():
    hub = V.Hub("default", "tcp/127.0.0.1:1")
    q, _ = hub.subscribe()
    agents = np.zeros((2, 7), np.float32)
    obstacles = np.ones((1, 6), np.float32)
    for step in range(3):
        agents[:, 0] = step
        hub.on_state(sample("envopt/default/w1/state", P.Frame("w1", 1, step, {"kind": "state"}, {"agents": agents, "obstacles": obstacles})))
        hub.tick()
    snap = hub.snapshot()
    assert [w["world"] for w in snap["worlds"]] == ["w1"] and [p[0] for p in snap["worlds"][0]["trails"][0]] == [0, 1, 2]
    hub._pushed["w1"] -= V.GONE_S + 1  # silent for longer than GONE_S, and no longer listed
    hub.set_listing([])
    hub.tick()
    assert messages(q)[-1]["removed"] == ["w1"] and hub.snapshot()["worlds"] == []
