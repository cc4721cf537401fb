"""Key expressions and ids, as the Rust crate's ``protocol/src/keys.rs`` has them (see
``protocol/README.md``); :mod:`envopt.protocol` re-exports every name here."""


# Key expressions (see protocol/README.md).
def namespace_ctl(ns: str) -> str:
    return f"envopt/{ns}/ctl"


def world_ctl(ns: str, world: str) -> str:
    return f"envopt/{ns}/{world}/ctl"


def observation_key(ns: str, world: str, obstacle: int | str) -> str:
    return f"envopt/{ns}/{world}/obs/{obstacle}"


def action_key(ns: str, world: str, obstacle: int | str) -> str:
    return f"envopt/{ns}/{world}/act/{obstacle}"


# The id in an empty slot of an observation message's ``neighbours`` (the daemon's u32::MAX).
NO_NEIGHBOUR = 0xFFFFFFFF


def message_key(ns: str, world: str, to: int | str, sender: int | str, layer: int | str) -> str:
    """Obstacle ``sender``'s hidden state of round ``layer`` for obstacle ``to`` (K > 1), put once
    per listener: receiver first, so that a worker's inbox is one key expression (:func:`inbox_key`);
    the sender stays in the key, where the ACL checks it. ``"*"`` for any."""
    return f"envopt/{ns}/{world}/msg/{to}/{sender}/{layer}"


def inbox_key(ns: str, world: str, to: int | str) -> str:
    """Every round message sent to obstacle ``to``: what its worker subscribes to, once."""
    return message_key(ns, world, to, "*", "*")


def state_key(ns: str, world: str) -> str:
    return f"envopt/{ns}/{world}/state"


def episode_key(ns: str, world: str) -> str:
    """Where the daemon puts a world's episode summary at each episode's end; ``"*"`` for any."""
    return f"envopt/{ns}/{world}/episode"


def daemon_token(ns: str) -> str:
    return f"envopt/{ns}/daemon"


def owner_ctl(ns: str, owner: str) -> str:
    """Where ``owner`` sends its namespace requests: a create there is ``owner``'s (the key an ACL
    binds to a certificate's common name)."""
    return f"envopt/{ns}/owner/{owner}/ctl"


def owner_token(ns: str, owner: str, session: str) -> str:
    """The liveliness token a client holds for the worlds it creates as ``owner``."""
    return f"envopt/{ns}/owner/{owner}/{session}"


def worker_token(ns: str, world: str, obstacle: int | str) -> str:
    """The liveliness token obstacle ``obstacle``'s worker declares while it runs; ``"*"`` for any."""
    return f"envopt/{ns}/{world}/worker/{obstacle}"


def claim_token(ns: str, world: str, obstacle: int | str, zid: str) -> str:
    """The liveliness token of a claim on ``obstacle`` (``--obstacle auto``) by the session ``zid``;
    ``"*"`` for any."""
    return f"envopt/{ns}/{world}/claim/{obstacle}/{zid}"


# Ids, as protocol/src/keys.rs checks them: 1-64 ASCII letters, digits, '-', '_' and '.', so that
# nothing zenoh treats specially (`*`, `$`, `/`, `?`, `#`, whitespace) gets into a key; a world id
# is also none of the names a namespace-level key uses.
MAX_ID_LEN = 64
RESERVED_WORLD_IDS = ("ctl", "daemon", "owner")
_ID_KINDS = ("namespace", "world", "owner")


def id_rule(what: str) -> str:
    """The rule a ``what`` id (``"namespace"``, ``"world"`` or ``"owner"``) follows, for messages."""
    if what not in _ID_KINDS:
        raise ValueError(f"id kind {what!r}: one of {_ID_KINDS}")
    rule = f"1-{MAX_ID_LEN} ASCII letters, digits, '-', '_' or '.'"
    if what != "world":
        return rule
    *first, last = RESERVED_WORLD_IDS
    return f"{rule}, not {', '.join(map(repr, first))} or {last!r}"


def id_error(what: str, value: object) -> str | None:
    """Why ``value`` is not a valid ``what`` id, or None if it is: exactly what ``keys.rs``'s
    ``namespace``, ``world`` and ``owner`` refuse (empty, longer than 64, a character other than an
    ASCII letter, digit, '-', '_' or '.'; for a world, also a reserved id)."""
    rule = id_rule(what)
    ok = isinstance(value, str) and 1 <= len(value) <= MAX_ID_LEN and all(c.isascii() and (c.isalnum() or c in "-_.") for c in value)
    if not ok or (what == "world" and value in RESERVED_WORLD_IDS):
        return f"{what} {value!r}: {rule}"
    return None


def valid_id(s: object, what: str = "namespace") -> bool:
    """Whether ``s`` is a valid ``what`` id (a namespace's and an owner's rule are the same; a world
    id also refuses :data:`RESERVED_WORLD_IDS`)."""
    return id_error(what, s) is None


def check_id(what: str, value: str) -> str:
    """``value`` if it is a valid ``what`` id; ``ValueError`` naming it otherwise."""
    error = id_error(what, value)
    if error is not None:
        raise ValueError(error)
    return value
