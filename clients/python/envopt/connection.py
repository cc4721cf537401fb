"""The connection arguments every command shares, and the private daemon of ``--spawn-daemon``.

A command adds the flags it takes, in this order, with :func:`add_arguments`:

- ``--endpoint`` (default ``tcp/127.0.0.1:7447``): the daemon's, or its router's, zenoh endpoint;
- ``--namespace`` (default ``default``);
- ``--zenoh-config FILE`` (default: ``$ENVOPT_ZENOH_CONFIG``): a zenoh configuration file for
  TLS and the like (see :func:`envopt.client.zenoh_config`);
- ``--spawn-daemon``: start a private ``envopt serve --no-state`` on a free loopback port instead.

:func:`check_arguments` refuses a malformed endpoint, namespace or zenoh file before anything
starts. :func:`connect` gives the command's :class:`Connection` (the endpoint to use, and the
private daemon, stopped when the command ends), or None after saying on stderr why
``--spawn-daemon`` could not start one (the command exits with status 2).
"""

import argparse
import os
import sys
from types import TracebackType
from typing import Any, Self

from . import protocol as P
from .client import DEFAULT_ENDPOINT, ZENOH_CONFIG_ENV, Client, zenoh_config
from .daemon import SpawnedDaemon

SPAWN_HELP = "start a private daemon from the built envopt binary"
ZENOH_CONFIG_HELP = f"a zenoh configuration file (JSON5) for TLS and the like; default: ${ZENOH_CONFIG_ENV}"
# What --spawn-daemon starts: a daemon that writes no state file (it lives as long as the command).
SERVE_ARGS = ("--no-state",)


def add_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    endpoint: bool = True,
    namespace: bool = True,
    zenoh_config: bool = False,
    spawn_daemon: bool = False,
    endpoint_help: str | None = None,
    spawn_help: str | None = SPAWN_HELP,
) -> None:
    """Adds the chosen connection flags to ``parser``, in the order of the module's list.
    ``endpoint_help`` and ``spawn_help``: the help texts (``--endpoint`` has none by default)."""
    if endpoint:
        parser.add_argument("--endpoint", default=DEFAULT_ENDPOINT, help=endpoint_help)
    if namespace:
        parser.add_argument("--namespace", default="default")
    if zenoh_config:
        parser.add_argument("--zenoh-config", metavar="FILE", help=ZENOH_CONFIG_HELP)
    if spawn_daemon:
        parser.add_argument("--spawn-daemon", action="store_true", help=spawn_help)


def check_arguments(args: argparse.Namespace) -> None:
    """``ValueError`` naming the flag for a namespace that is not an id, a malformed endpoint or
    an unreadable zenoh configuration file (of the flags ``args`` has)."""
    namespace = getattr(args, "namespace", None)
    if namespace is not None and not P.valid_id(namespace, "namespace"):
        raise ValueError(f"--namespace {namespace!r}: {P.id_rule('namespace')}")
    if hasattr(args, "endpoint"):
        zenoh_config(args.endpoint, getattr(args, "zenoh_config", None))


class Connection:
    """Where a command's daemon is: ``endpoint``, or with ``spawn_daemon`` a private daemon
    (``envopt serve`` with ``serve_args``) on a free loopback port, stopped by :meth:`close` or
    at the end of a ``with`` block. Raises ``FileNotFoundError`` when there is no binary to spawn."""

    def __init__(
        self,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        zenoh_config: str | os.PathLike | None = None,
        spawn_daemon: bool = False,
        serve_args: tuple[str, ...] = SERVE_ARGS,
    ) -> None:
        self.daemon = SpawnedDaemon(*serve_args) if spawn_daemon else None
        self.endpoint = self.daemon.endpoint if self.daemon else endpoint
        self.namespace, self.zenoh_config = namespace, zenoh_config

    @classmethod
    def from_arguments(cls, args: argparse.Namespace, serve_args: tuple[str, ...] = SERVE_ARGS) -> Self:
        """The connection the flags of :func:`add_arguments` describe (those ``args`` lacks take their defaults)."""
        return cls(
            getattr(args, "endpoint", DEFAULT_ENDPOINT),
            getattr(args, "namespace", "default"),
            getattr(args, "zenoh_config", None),
            bool(getattr(args, "spawn_daemon", False)),
            serve_args,
        )

    def client(self, **options: Any) -> Client:
        """A :class:`~envopt.client.Client` of this endpoint, namespace and zenoh file (``options``:
        the client's other keywords)."""
        return Client(self.endpoint, self.namespace, zenoh_config=self.zenoh_config, **options)

    def close(self) -> None:
        """Stops the private daemon, if any (again: nothing)."""
        if self.daemon is not None:
            self.daemon.stop()
            self.daemon = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        self.close()


def connect(args: argparse.Namespace, prog: str, serve_args: tuple[str, ...] = SERVE_ARGS) -> Connection | None:
    """:meth:`Connection.from_arguments`, or None after printing ``<prog>: <reason>`` on stderr when
    ``--spawn-daemon`` finds no daemon binary (the command then returns 2)."""
    try:
        return Connection.from_arguments(args, serve_args)
    except FileNotFoundError as e:  # --spawn-daemon without a binary
        print(f"{prog}: {e}", file=sys.stderr)
        return None
