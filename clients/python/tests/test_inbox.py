"""A worker host's inbox (``decentralized.worker.Inbox``): the host is woken when every
observation it expects is in, and by itself when some never come (real threads; the channels
are a lone zenoh session's, no network)."""

import threading
import time

import zenoh

from envopt.decentralized.worker import _RING, Inbox


def later(delay: float, *puts: tuple[Inbox, int, bytes]) -> threading.Thread:
    def run() -> None:
        time.sleep(delay)
        for inbox, j, payload in puts:
            inbox.put(j, payload)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_the_host_is_woken_when_the_expected_are_in_with_every_sample() -> None:
    inbox = Inbox()
    later(0.05, (inbox, 0, b"a"), (inbox, 1, b"b"), (inbox, 0, b"c")).join()
    assert inbox.take({0, 1}, 0.1, 3.0) == {0: [b"a", b"c"], 1: [b"b"]}
    t = later(0.05, (inbox, 1, b"d"), (inbox, 0, b"e"))
    start = time.monotonic()
    assert inbox.take({0, 1}, 10.0, 30.0) == {1: [b"d"], 0: [b"e"]}
    assert time.monotonic() - start < 5.0, "woken by the last expected sample, not by the gather wait"
    t.join()


def test_nothing_within_the_tick_is_nothing() -> None:
    inbox = Inbox()
    start = time.monotonic()
    assert inbox.take({0}, 0.01, 0.2) == {}
    assert 0.15 <= time.monotonic() - start < 5.0


def test_a_sample_that_never_comes_holds_the_others_up_for_about_the_gather_time_only() -> None:
    """Observations flow (one came just now); then a step's come for obstacles 0 and 1 but not 2,
    while the host waits: nobody wakes it at 0's or 1's, yet it takes them within about two
    gather waits (0.1 s each), not at the tick (3 s)."""
    inbox = Inbox()
    inbox.put(2, b"old")
    assert inbox.take({2}, 0.1, 3.0) == {2: [b"old"]}
    t = later(0.05, (inbox, 0, b"x"), (inbox, 1, b"y"))
    got: list[dict[int, list[bytes]]] = []
    start = time.monotonic()
    host = threading.Thread(target=lambda: got.append(inbox.take({0, 1, 2}, 0.1, 3.0)), daemon=True)
    host.start()
    host.join(10.0)
    took = time.monotonic() - start
    t.join()
    assert not host.is_alive(), "the host never took the samples that came"
    assert got == [{0: [b"x"], 1: [b"y"]}]
    assert took < 1.5, f"held up {took:.2f} s"


class CountingCondition(threading.Condition):
    def __init__(self) -> None:
        super().__init__()
        self.waits = 0

    def wait(self, timeout: float | None = None) -> bool:
        self.waits += 1
        return super().wait(timeout)


def test_only_a_host_looks_by_itself_between_steps() -> None:
    """Between steps a host looks every gather wait (a step's first sample wakes nobody); a
    worker of one obstacle is woken by its one sample and sleeps the whole tick (18 processes
    waking 100 times a second each cost realtime at 10 obstacles its 20 ms period)."""
    waits = {}
    for expected in ({0}, {0, 1}):
        inbox = Inbox()
        inbox._cv = cv = CountingCondition()
        inbox.put(0, b"a")
        inbox.put(1, b"b")
        assert inbox.take(expected, 0.01, 3.0)
        assert inbox.take(expected, 0.01, 0.3) == {}
        waits[len(expected)] = cv.waits
    assert waits[1] == 1 and waits[2] >= 10, waits


def lone_session() -> zenoh.Session:
    """A zenoh peer that talks to nobody (no scouting, no listener): its own puts reach its own
    subscribers, through the same zenoh threads and channels as a router's samples."""
    import json

    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([]))
    return zenoh.open(conf)


def test_a_host_takes_its_channels_samples_when_the_bell_rings() -> None:
    """Obstacles 0 and 1 come through zenoh ring channels (no Python in zenoh's thread), obstacle
    2 (the last, the bell) through a callback: when the bell's sample comes, the host takes the
    channels' samples with it, at once (not at the gather wait), and the channels keep the
    newest samples only."""
    with lone_session() as s:
        inbox = Inbox()
        subs = [s.declare_subscriber(f"t/obs/{j}", zenoh.handlers.RingChannel(_RING)) for j in (0, 1)]
        for j, sub in enumerate(subs):
            inbox.attach(j, sub.handler)
        bell = s.declare_subscriber("t/obs/2", zenoh.handlers.Callback(lambda x: inbox.put(2, x.payload.to_bytes()), indirect=False))
        got: list[dict[int, list[bytes]]] = []
        host = threading.Thread(target=lambda: got.append(inbox.take({0, 1, 2}, 10.0, 30.0)), daemon=True)
        host.start()
        time.sleep(0.05)
        start = time.monotonic()
        for k in range(_RING + 2):
            s.put("t/obs/0", f"a{k}")
        s.put("t/obs/1", "b")
        s.put("t/obs/2", "c")
        host.join(10.0)
        took = time.monotonic() - start
        assert not host.is_alive(), "the bell did not wake the host"
        assert took < 5.0, f"woken after {took:.2f} s: by the gather wait, not the bell"
        assert got == [{0: [f"a{k}".encode() for k in range(2, _RING + 2)], 1: [b"b"], 2: [b"c"]}]
        bell.undeclare()


def test_a_host_takes_its_channels_samples_by_itself_when_the_bell_never_rings() -> None:
    """Observations flow (the bell rang just now), then a step's come for obstacle 0 only, through
    its channel: nobody wakes the host, yet it takes the sample within about two gather waits
    (0.1 s each), not at the tick (3 s)."""
    with lone_session() as s:
        inbox = Inbox()
        sub = s.declare_subscriber("t/obs/0", zenoh.handlers.RingChannel(4))
        inbox.attach(0, sub.handler)
        inbox.put(1, b"old")
        assert inbox.take({1}, 0.1, 3.0) == {1: [b"old"]}
        got: list[dict[int, list[bytes]]] = []
        start = time.monotonic()
        host = threading.Thread(target=lambda: got.append(inbox.take({0, 1}, 0.1, 3.0)), daemon=True)
        host.start()
        time.sleep(0.03)
        s.put("t/obs/0", "x")
        host.join(10.0)
        took = time.monotonic() - start
        assert got == [{0: [b"x"]}]
        assert took < 1.5, f"held up {took:.2f} s"
