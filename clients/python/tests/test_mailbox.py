"""The worker's mailbox: a message counts as received whatever it holds, and is kept only when its
key (``…/msg/<to>/<from>/<layer>``) names this worker, the body's sender and the body's round."""

import numpy as np

from envopt import protocol as P
from envopt.decentralized.mailbox import Mailbox


def message(sender: int, layer: int = 1) -> bytes:
    body = {"kind": "message", "obstacle": sender, "layer": layer}
    return P.encode(P.Frame("w", 1, 0, body, {"hidden": np.ones(4, np.float32), "position": np.zeros(2, np.float32)}))


def test_the_key_names_the_receiver_the_sender_and_the_round() -> None:
    box = Mailbox(me=3, hidden=4, layers=2)
    assert P.inbox_key("ns", "w", 3) == "envopt/ns/w/msg/3/*/*"
    box.put(message(5), P.message_key("ns", "w", 3, 5, 1))
    box.put(message(6), P.message_key("ns", "w", 3, 7, 1))  # a body speaking for another sender
    box.put(message(6), P.message_key("ns", "w", 4, 6, 1))  # another worker's message
    box.put(b"junk", P.message_key("ns", "w", 3, 8, 1))
    got = box.wait((1, 0, 1), {5, 6}, deadline=0.0)
    assert set(got) == {5}
    assert (box.received, box.refused) == (4, 3)


def test_rounds_older_than_the_keep_time_are_forgotten_and_newer_ones_kept(monkeypatch) -> None:
    """``forget_old`` drops every round whose first message came over ``_KEEP_S`` ago, oldest
    first, and keeps the rest, including a late message to an old round that is still kept."""
    import time

    from envopt.decentralized import mailbox

    monkeypatch.setattr(mailbox, "_KEEP_S", 0.2)
    box = Mailbox(me=0, hidden=4, layers=3)
    h, pos = np.ones(4, np.float32), np.zeros(2, np.float32)
    for step in range(5):
        box.deliver((1, step, 1), 1, h, pos)
    time.sleep(0.3)
    box.deliver((1, 5, 1), 1, h, pos)
    box.deliver((1, 4, 1), 2, h, pos)  # a late message to a round that is old now
    box.forget_old()
    assert [s for s in range(6) if box.wait((1, s, 1), {1}, deadline=0.0)] == [5]
    box.deliver((1, 6, 2), 1, h, pos)
    box.forget_old()
    assert box.wait((1, 5, 1), {1}, deadline=0.0) and box.wait((1, 6, 2), {1}, deadline=0.0)
