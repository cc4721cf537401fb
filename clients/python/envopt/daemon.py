"""Starting a private daemon from the built ``envopt`` binary (for ``spawn_daemon=True`` and tests)."""

import ctypes
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .client import Client


def find_binary() -> pathlib.Path:
    """The daemon binary to spawn: ``$ENVOPT_BIN``; else the one the envopt-zenoh wheel installed
    beside this environment's Python (its scripts folder; outside a venv also the user scheme's,
    for ``pip install --user``); else ``envopt`` on the PATH; else the checkout's release build
    (``make build``). The path returned may not exist; :class:`SpawnedDaemon` says what to do."""
    env = os.environ.get("ENVOPT_BIN")
    if env:
        return pathlib.Path(env)
    name = "envopt.exe" if sys.platform == "win32" else "envopt"
    folders = [sysconfig.get_path("scripts")]
    if sys.prefix == sys.base_prefix:  # a venv's own install never goes to the user scheme
        folders.append(sysconfig.get_path("scripts", sysconfig.get_preferred_scheme("user")))
    for folder in folders:
        candidate = pathlib.Path(folder) / name
        if candidate.is_file():
            return candidate
    on_path = shutil.which("envopt")
    if on_path:
        return pathlib.Path(on_path)
    return pathlib.Path(__file__).resolve().parents[3] / "target" / "release" / "envopt"


def free_endpoint() -> str:
    """A ``tcp/127.0.0.1:<port>`` endpoint on a port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _die_with_parent() -> None:
    """In the child before exec: on Linux, SIGTERM when the parent dies (a killed trainer must
    not leave its private daemon behind). Elsewhere a no-op; ``stop()`` remains the normal path."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


class SpawnedDaemon:
    """An ``envopt serve`` child process on a free loopback port (or on ``endpoint``), its stderr
    appended to ``log`` if given; it dies with its parent."""

    def __init__(
        self, *extra_args: str, binary: "str | os.PathLike[str] | None" = None, endpoint: str | None = None, log: "str | os.PathLike[str] | None" = None
    ) -> None:
        binary = pathlib.Path(binary) if binary else find_binary()
        if not binary.exists():
            raise FileNotFoundError(
                f"no envopt binary at {binary}: install the envopt-zenoh wheel (it carries the daemon), build it (make build, or cargo install --path server), or set ENVOPT_BIN"
            )
        self.endpoint = endpoint or free_endpoint()
        args = list(extra_args)
        # The first namespace served (``--namespace NS``), which readiness is checked on.
        self.namespace = next((args[k + 1] for k, a in enumerate(args[:-1]) if a == "--namespace"), "default")
        self._log = open(log, "ab") if log else None  # noqa: SIM115 (open for the child's life)
        self.proc = subprocess.Popen(
            [str(binary), "serve", "--listen", self.endpoint, *extra_args],
            stdout=subprocess.DEVNULL,
            stderr=self._log or subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )

    def wait_ready(self, timeout: float = 20.0, zenoh_config: "str | os.PathLike[str] | None" = None) -> None:
        """Returns once the daemon answers the hello handshake (``DaemonUnavailable`` after
        ``timeout``); ``zenoh_config``: the client's zenoh file (a TLS daemon's certificates)."""
        from .client import Client

        with Client(self.endpoint, self.namespace, connect_timeout=timeout, zenoh_config=zenoh_config, owner=False):
            pass

    def kill(self) -> None:
        """SIGKILL, and reap it."""
        self.proc.kill()
        self.proc.wait(10)
        self._close_log()

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after ``timeout``; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        self._close_log()
        return self.proc.returncode

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def connect(endpoint: str, namespace: str, spawn_daemon: bool, timeout: float) -> tuple["Client", SpawnedDaemon | None]:
    """A client to ``endpoint`` (or to a private daemon when ``spawn_daemon``); returns
    ``(client, daemon or None)``."""
    from .client import Client

    daemon = SpawnedDaemon() if spawn_daemon else None
    try:
        client = Client(daemon.endpoint if daemon else endpoint, namespace, timeout=timeout, connect_timeout=timeout)
    except BaseException:
        if daemon is not None:
            daemon.stop()
        raise
    return client, daemon


def release(client: "Client | None", daemon: SpawnedDaemon | None, worlds: Iterable[str]) -> None:
    """Closes ``worlds`` (best effort), the client, and the private daemon if any."""
    from . import protocol as P

    if client is not None and client.session is not None:
        try:
            # All at once, one deadline: a daemon that went away fails at once, a stopped one costs
            # 1.5 s, not 1.5 s a world; a world that is gone already does not keep the others open.
            client.request_many([(P.world_ctl(client.namespace, w), P.Frame(w, 0, 0, {"kind": "close"})) for w in worlds], timeout=1.0)
        except Exception:  # noqa: BLE001 (best effort: a broken session must still be closed)
            pass
        client.close()
    if daemon is not None:
        daemon.stop()
