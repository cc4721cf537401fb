"""``python -m envopt.view``: the live view in the browser, against a real daemon, looked at by
real headless Chromium (Debian's ``chromium``), driven over its DevTools pipe: the same page is
captured twice while a world steps, and the two pictures of the world's canvas must differ and
must show agents and obstacles; the SPL the page shows at an episode's end must be the
daemon's. Skipped when ``chromium`` is not on the PATH (``apt-get install chromium``)."""

import base64
import json
import queue
import re
import shutil
import signal
import socket
import struct
import subprocess
import threading
import time
import urllib.request
import zlib

import numpy as np
import pytest
from envopt import Client
from envopt.daemon import SpawnedDaemon, free_endpoint

from conftest import BIN, PY, wait_for

CHROMIUM = shutil.which("chromium")
WORLD = "live"
# The page's first agent colours (PALETTE in envopt/view/static/view.js), as RGB.
AGENT_COLOURS = [(0xD6, 0x27, 0x28), (0x1F, 0x77, 0xB4), (0x2C, 0xA0, 0x2C), (0x94, 0x67, 0xBD)]
OBSTACLE_FILL = (0x8D, 0x96, 0xA0)


@pytest.fixture
def state_daemon(tmp_path):
    """A daemon that publishes the state stream (conftest's ``Daemon`` runs with ``--no-state``)."""
    d = SpawnedDaemon(binary=BIN, log=tmp_path / "daemon.log")
    try:
        d.wait_ready()
        yield d
    finally:
        d.stop()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ViewProcess:
    """``python -m envopt.view`` as a child process, serving once the constructor returns."""

    def __init__(self, *args: str, timeout: float = 30.0) -> None:
        self.proc = subprocess.Popen([PY, "-m", "envopt.view", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=lambda: [lines.put(x) for x in self.proc.stdout], daemon=True).start()
        try:
            self.url = lines.get(timeout=timeout).strip()
        except queue.Empty:
            self.proc.kill()
            raise TimeoutError(f"envopt.view printed no URL within {timeout} s: {self.proc.communicate(timeout=10)[1]}") from None

    def json(self, path: str = "state.json") -> dict:
        with urllib.request.urlopen(self.url + path, timeout=5) as r:
            return json.load(r)

    def terminate(self, timeout: float = 10.0) -> tuple[int, str]:
        """SIGTERM; ``(exit status, stderr)``."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate(timeout=10)
            return -9, err
        return self.proc.returncode, err


class Stepper(threading.Thread):
    """Steps one world with random obstacle moves, about 50 steps a second, resetting it at the end
    of every episode; ``summaries[episode]`` is the summary each step reply closed an episode with."""

    def __init__(self, endpoint: str, world: str, config: str) -> None:
        super().__init__(daemon=True)
        self.client = Client(endpoint)
        self.world = world
        self.spec = self.client.create(world, config=config)
        self.summaries: dict[int, dict] = {}
        self.steps = 0
        self.error: BaseException | None = None
        self._halt = threading.Event()

    def run(self) -> None:
        rng = np.random.default_rng(0)
        high, rows = self.spec["action"]["high"], self.spec["action"]["rows"]
        try:
            seed = 0
            _, episode = self.client.reset(self.world, seed)
            step = 0
            while not self._halt.is_set():
                _, _, out = self.client.step(self.world, episode, step, rng.uniform(-high, high, (rows, 2)))
                step += 1
                self.steps += 1
                if out["terminated"] or out["truncated"]:
                    self.summaries[episode] = out["info"]["episode"]
                    seed += 1
                    _, episode = self.client.reset(self.world, seed)
                    step = 0
                self._halt.wait(0.02)
        except BaseException as e:  # noqa: BLE001 (reported by stop())
            self.error = e

    def stop(self) -> None:
        self._halt.set()
        self.join(10)
        self.client.close()
        assert self.error is None, f"stepping failed: {self.error!r}"


class Chromium:
    """Headless Chromium driven over ``--remote-debugging-pipe`` (its fds 3 and 4, here its stdin
    and stdout through ``sh``): DevTools messages separated by NUL bytes."""

    def __init__(self, profile, width: int = 900, height: int = 700) -> None:
        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe", f"--user-data-dir={profile}"]
        args += [f"--window-size={width},{height}", "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--mute-audio", "about:blank"]
        self.proc = subprocess.Popen(
            ["sh", "-c", 'exec "$@" 3<&0 4>&1 </dev/null >/dev/null', "sh", *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
        )
        self._messages: queue.SimpleQueue = queue.SimpleQueue()
        self._id = 0
        threading.Thread(target=self._read, daemon=True).start()
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, page=True)

    def _read(self) -> None:
        buf = b""
        while chunk := self.proc.stdout.read1(1 << 16):
            buf += chunk
            *messages, buf = buf.split(b"\0")
            for m in messages:
                self._messages.put(json.loads(m))
        self._messages.put(None)

    def call(self, method: str, params: dict | None = None, page: bool = False, timeout: float = 30.0) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}} | ({"sessionId": self.session} if page else {})
        self.proc.stdin.write(json.dumps(msg).encode() + b"\0")
        self.proc.stdin.flush()
        deadline = time.monotonic() + timeout
        while True:
            m = self._messages.get(timeout=max(deadline - time.monotonic(), 0.01))  # queue.Empty past the deadline
            assert m is not None, f"chromium went away during {method}"
            if m.get("id") == self._id:
                assert "error" not in m, f"{method}: {m['error']}"
                return m["result"]

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True}, page=True)["result"].get("value")

    def screenshot(self, clip: dict | None = None) -> bytes:
        params = {"format": "png"} | ({"clip": clip | {"scale": 1}} if clip else {})
        return base64.b64decode(self.call("Page.captureScreenshot", params, page=True)["data"])

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5)
        except Exception:  # noqa: BLE001 (killed below anyway)
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def png_pixels(data: bytes) -> np.ndarray:
    """RGB [h, w, 3] of an 8-bit, non-interlaced RGB or RGBA PNG (what Chromium writes)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, header = 8, [], None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    w, h, depth, colour, _, _, interlace = header
    assert depth == 8 and colour in (2, 6) and interlace == 0, header
    bpp = 3 if colour == 2 else 4
    raw = zlib.decompress(b"".join(idat))
    stride = 1 + w * bpp
    prev = bytearray(w * bpp)
    rows = []
    for y in range(h):
        kind, line = raw[y * stride], bytearray(raw[y * stride + 1 : (y + 1) * stride])
        if kind == 1:
            for i in range(bpp, len(line)):
                line[i] = (line[i] + line[i - bpp]) & 255
        elif kind == 2:
            line = bytearray((a + b) & 255 for a, b in zip(line, prev, strict=True))
        elif kind == 3:
            for i in range(len(line)):
                line[i] = (line[i] + ((line[i - bpp] if i >= bpp else 0) + prev[i]) // 2) & 255
        elif kind == 4:
            for i in range(len(line)):
                a, b, c = (line[i - bpp], prev[i], prev[i - bpp]) if i >= bpp else (0, prev[i], 0)
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    return np.frombuffer(b"".join(rows), np.uint8).reshape(h, w, bpp)[..., :3]


def count_colour(img: np.ndarray, rgb: tuple[int, int, int]) -> int:
    return int(np.all(img == np.array(rgb, np.uint8), axis=-1).sum())


def panel_text(browser: Chromium, selector: str) -> str:
    return browser.evaluate(f"(document.querySelector('.panel[data-world=\"{WORLD}\"] {selector}') || {{}}).textContent || ''")


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_page_shows_the_world_moving_and_the_episode_spl(state_daemon, tmp_path):
    view = ViewProcess("--endpoint", state_daemon.endpoint, "--port", str(free_port()))
    stepper = browser = None
    try:
        # The world is created after the view started: the page finds it in the stream.
        stepper = Stepper(state_daemon.endpoint, WORLD, "[online]\nobstacles = 6\nmax_steps = 60\n")
        stepper.start()
        browser = Chromium(tmp_path / "chromium")
        browser.call("Page.navigate", {"url": view.url}, page=True)
        step_of = lambda: int(m.group(1)) if (m := re.search(r"step (\d+)", panel_text(browser, ".meta"))) else None  # noqa: E731
        wait_for(lambda: step_of() is not None, 30, "the world's panel on the page")
        rect = browser.evaluate(f"JSON.stringify(document.querySelector('.panel[data-world=\"{WORLD}\"] canvas').getBoundingClientRect())")
        r = json.loads(rect)
        clip = {"x": r["x"], "y": r["y"], "width": r["width"], "height": r["height"]}
        assert r["width"] >= 300 and r["height"] >= 300, r

        first_step = step_of()
        first = browser.screenshot(clip)
        wait_for(lambda: (s := step_of()) is not None and s != first_step, 15, "the page's step to move on", every=0.3)
        time.sleep(0.3)
        second = browser.screenshot(clip)
        (tmp_path / "first.png").write_bytes(first)
        (tmp_path / "second.png").write_bytes(second)
        (tmp_path / "page.png").write_bytes(browser.screenshot())
        a, b = png_pixels(first), png_pixels(second)
        assert a.shape == b.shape and a.shape[0] >= 300, (a.shape, b.shape)
        for img, name in ((a, "first"), (b, "second")):
            colours = len(np.unique(img.reshape(-1, 3), axis=0))
            agents = sum(count_colour(img, c) for c in AGENT_COLOURS)
            obstacles = count_colour(img, OBSTACLE_FILL)
            assert colours >= 8 and agents >= 300 and obstacles >= 2000, (
                f"{name} canvas looks blank: {colours} colours, {agents} agent pixels, {obstacles} obstacle pixels ({tmp_path})"
            )
        changed = int(np.any(a != b, axis=-1).sum())
        assert changed >= 200, f"the canvas did not change between steps {first_step} and {step_of()}: {changed} pixels ({tmp_path})"

        # An episode ends (60 steps, ~1.5 s): the page shows its SPL, the daemon's.
        def shown_episode():
            m = re.search(r"episode (\d+) ended: SPL (\d\.\d{3})", panel_text(browser, ".last"))
            return m and int(m.group(1)) in stepper.summaries and (int(m.group(1)), m.group(2))

        episode, spl = wait_for(shown_episode, 30, "an episode's SPL on the page", every=0.2)
        assert spl == f"{stepper.summaries[episode]['spl']:.3f}", (spl, stepper.summaries[episode])
        snapshot = view.json()
        shown = {e["world"]: e for e in snapshot["episodes"]}[WORLD]
        assert shown["summary"]["spl"] == stepper.summaries[shown["episode"]]["spl"]
        assert snapshot["worlds"][0]["bounds"] == stepper.spec["bounds"]
        assert snapshot["counts"]["streamed"] > 0, snapshot["counts"]
    finally:
        try:
            if browser is not None:
                browser.close()
            if stepper is not None:
                stepper.stop()
        finally:
            status, err = view.terminate()
    assert status == 0, err
    assert "Traceback" not in err, err


def test_view_polls_a_daemon_without_the_state_stream(daemon):
    """``serve --no-state`` publishes no state: the view asks the world for it, and the episode
    summaries (always published) still come."""
    view = ViewProcess("--endpoint", daemon.endpoint, "--port", "0")
    try:
        with Client(daemon.endpoint) as c:
            spec = c.create("quiet", config="[online]\nobstacles = 3\nmax_steps = 12\n")
            _, episode = c.reset("quiet", 5)
            for k in range(12):
                _, _, out = c.step("quiet", episode, k, np.zeros((3, 2), np.float32))
            summary = out["info"]["episode"]
            _, _ = c.reset("quiet", 6)
            _, _, _ = c.step("quiet", episode + 1, 0, np.zeros((3, 2), np.float32))

            def shown():
                s = view.json()
                w = {m["world"]: m for m in s["worlds"]}.get("quiet")
                return w is not None and (w["episode"], w["step"]) == (episode + 1, 1) and s["episodes"] and s

            s = wait_for(shown, 15, "the quiet world's last state in the view")
            assert s["worlds"][0]["bounds"] == spec["bounds"]
            assert s["counts"]["polled"] > 0 and s["counts"]["streamed"] == 0, s["counts"]
            assert s["episodes"][0]["episode"] == episode and s["episodes"][0]["summary"]["spl"] == summary["spl"]
            c.close_world("quiet")
            wait_for(lambda: not view.json()["worlds"], 15, "the closed world to leave the view")
    finally:
        status, err = view.terminate()
    assert status == 0 and "Traceback" not in err, err


def test_every_moving_world_is_polled_when_they_outnumber_a_batch(daemon):
    """80 worlds moving on a ``--no-state`` daemon: more than the poller can ask every 0.2 s
    (32 a round), so it must take the longest-waiting first, or the first 64 names would take
    every round and the rest never be shown."""
    n, obstacles = 80, 2
    worlds = [f"many{k:03d}" for k in range(n)]
    view = ViewProcess("--endpoint", daemon.endpoint, "--port", "0")
    try:
        with Client(daemon.endpoint) as c:
            for w in worlds:
                c.create(w, config=f"[online]\nobstacles = {obstacles}\nmax_steps = 100000\n")
            episodes = [e for _, e in c.reset_many(worlds, range(n))]
            steps = [0] * n
            deadline = time.monotonic() + 30

            def every_world_shown_moving():
                return all(m["step"] > 0 for m in view.json()["worlds"]) and len(view.json()["worlds"]) == n

            while not every_world_shown_moving():
                assert time.monotonic() < deadline, f"{sum(m['step'] > 0 for m in view.json()['worlds'])} of {n} worlds shown moving within 30 s"
                for _ in range(5):
                    _, _, out = c.step_many(list(zip(worlds, episodes, steps, strict=True)), np.zeros((n * obstacles, 2), np.float32))
                    steps = [s + 1 for s in steps]
                    for k in range(n):  # an episode that ended (its agents arrived) starts again
                        if out[k]["terminated"] or out[k]["truncated"]:
                            _, episodes[k] = c.reset(worlds[k], 1000 + k)
                            steps[k] = 0
                time.sleep(0.05)
    finally:
        status, err = view.terminate()
    assert status == 0 and "Traceback" not in err, err


def test_bad_input_is_one_line_and_exit_2():
    for args, message in (
        (["--endpoint", "localhost:7447"], "endpoint 'localhost:7447'"),
        (["--endpoint", "tcp/127.0.0.1:99999"], "port in 1..65535"),
        (["--namespace", "a/b"], "--namespace 'a/b'"),
    ):
        out = subprocess.run([PY, "-m", "envopt.view", *args], capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and message in out.stderr, (args, out.returncode, out.stderr)
        assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run([PY, "-m", "envopt.view", "--endpoint", free_endpoint(), "--port", str(port)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and f"cannot serve on http://127.0.0.1:{port}/: the port is in use" in out.stderr, out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
    # No daemon there: one line and exit 1 once the connection timeout has passed.
    out = subprocess.run(
        [PY, "-m", "envopt.view", "--endpoint", free_endpoint(), "--port", "0", "--connect-timeout", "1"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1 and "DaemonUnavailable" in out.stderr and out.stderr.count("\n") == 1, out.stderr
