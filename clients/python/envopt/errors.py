"""Typed exceptions; each carries the daemon's error code and message."""


class EnvOptError(Exception):
    """Any error reported by the daemon or met while talking to it."""

    def __init__(self, message: str, code: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


class DaemonUnavailable(EnvOptError):
    """No daemon answered (not running, unreachable, or it went away)."""


class ProtocolMismatch(EnvOptError):
    """The daemon speaks another protocol version, or sent something undecodable."""


class InvalidAction(EnvOptError):
    """Actions of the wrong shape, NaN, infinite or beyond the limits."""


class WorldNotFound(EnvOptError):
    """No world with that id in the namespace."""


class LeaseExpired(WorldNotFound):
    """The world was closed because its owner held no liveliness token for the daemon's lease
    grace (``envopt serve --lease-grace-ms``): a learner paused (SIGSTOP, a debugger, a long
    update) for longer than that loses its worlds. A :class:`WorldNotFound`, so code that
    recreates missing worlds handles it too."""


class Timeout(EnvOptError):
    """A reply did not arrive before the deadline."""


class ReplyLost(Timeout):
    """A reply came through shared memory (zenoh's, between processes of one host), and the
    daemon took its buffer back before this process read it: the process did not run for
    about 100 ms or more (stopped, in a debugger, starved of CPU). The request may have been
    carried out. The client asks once more for requests that give the same reply again (a
    step, spec, state, list or hello); this is raised for the others, or when that fails too.
    A :class:`Timeout`, so code that retries timeouts handles it too."""


class LimitExceeded(EnvOptError):
    """A request beyond one of the daemon's documented limits (worlds, batch size, reply size…);
    the message names the limit and its value."""


class ForkedProcess(EnvOptError):
    """This process was forked from one that had opened a zenoh session: zenoh's threads do not
    survive a fork, and a session opened or closed in the child hangs. Raised instead of the hang;
    start such processes with the ``forkserver`` or ``spawn`` method."""


class NoDisplay(EnvOptError):
    """``render_mode="human"`` where no window can open (no display, or no tkinter). The message
    names ``render_mode="rgb_array"``, which needs neither."""


class Overloaded(EnvOptError):
    """The daemon's request queue is full: retry later, or send fewer requests at a time."""


_BY_CODE: dict[str | None, type[EnvOptError]] = {
    "version_mismatch": ProtocolMismatch,
    "malformed": ProtocolMismatch,
    "invalid_action": InvalidAction,
    "world_not_found": WorldNotFound,
    "lease_expired": LeaseExpired,
    "shutting_down": DaemonUnavailable,
    "limit_exceeded": LimitExceeded,
    # A reply that would exceed the frame limits is a limit too (use smaller batches).
    "too_large": LimitExceeded,
    "overloaded": Overloaded,
}


def from_reply(code: str | None, message: str) -> EnvOptError:
    """The exception for an error reply (:class:`EnvOptError` itself for codes without a class)."""
    return _BY_CODE.get(code, EnvOptError)(message, code)
