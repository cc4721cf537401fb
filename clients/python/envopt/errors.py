"""Typed exceptions; each carries the daemon's error code and message."""


class EnvOptError(Exception):
    """Any error reported by the daemon or met while talking to it."""

    def __init__(self, message, code=None):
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


class Timeout(EnvOptError):
    """A reply did not arrive before the deadline."""


_BY_CODE = {
    "version_mismatch": ProtocolMismatch,
    "malformed": ProtocolMismatch,
    "invalid_action": InvalidAction,
    "world_not_found": WorldNotFound,
    "shutting_down": DaemonUnavailable,
}


def from_reply(code, message):
    """The exception for an error reply."""
    return _BY_CODE.get(code, EnvOptError)(message, code)
