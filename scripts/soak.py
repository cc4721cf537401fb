"""An hour of mixed load with faults against one daemon (``make soak``; not in CI).

    python scripts/soak.py [--minutes 60] [--fault-every-s 180] [--out runs/soak]

At the same time, against one ``envopt serve`` (its own router, recording every episode):
- two batched learners (8 worlds each, one ``step_many`` per step), one of them in a network
  namespace of its own behind a veth pair (when this runs as root with ``ip netns``);
- a lockstep rollout of 4 obstacles, one worker process each (``envopt.rollout.Launcher``);
- 4 realtime worlds ticking every 50 ms;
- the live view (``python -m envopt.view``), its page fetched every 30 s;
- a hostile client replaying the robustness probes: undecodable and truncated frames, a
  request beyond ``--max-request-bytes``, pipelined heavy steps, NaN actions, forged actions,
  junk owner tokens, steps on closed worlds.

Faults, one every ``--fault-every-s`` in turn: a worker SIGKILLed (restarted 10 s later), a
learner SIGSTOPped for 20 s, the daemon restarted (SIGTERM, then a new one on the same
endpoints), the namespace's link down for 15 s.

Reported (``OUT/report.json`` and ``OUT/report.md``): errors by kind per client, replies lost
(a request that got neither a reply nor a typed error, outside the fault windows that explain
it: must be 0), the daemon's RSS over time, p99 step latency per client per 5 minutes, and
whether every recording the daemon kept replays.

Child roles (started by the driver): ``soak.py learner ENDPOINT NAME WORLDS OUT SECONDS`` and
``soak.py hostile ENDPOINT OUT SECONDS``.
"""

import argparse
import collections
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(os.environ.get("ENVOPT_BIN") or REPO / "target" / "release" / "envopt")
NETNS, VETH_ROOT, VETH_NS = "envopt-soak", "vsoakr", "vsoakn"
ROOT_IP, NS_IP = "10.203.0.1", "10.203.0.2"


def p99(xs: list[float]) -> float | None:
    return float(np.percentile(xs, 99)) if xs else None


# -- child: a batched learner -------------------------------------------------------------------


def learner(endpoint: str, name: str, worlds: int, out: str, seconds: float) -> int:
    from envopt import Client, EnvOptError

    stop_at = time.monotonic() + seconds
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    names = [f"{name}-{k}" for k in range(worlds)]
    errors: collections.Counter = collections.Counter()
    said: dict[str, str] = {}  # the last message of each kind of error
    lost: list[float] = []
    lat: list[float] = []
    steps = 0
    last_report = time.monotonic()
    client = None
    refs: list[list] = []
    rows = 0
    with open(out, "a") as fh:
        while time.monotonic() < stop_at:
            try:
                if client is None:
                    client = Client(endpoint, owner=name, timeout=5.0, connect_timeout=30.0)
                    have = set(client.worlds())
                    refs = []
                    for w in names:
                        if w not in have:
                            client.create(w, "online_continuous", config="[online]\nmax_steps = 300\n")
                        _, ep = client.reset(w, int(rng.integers(1 << 30)))
                        refs.append([w, ep, 0])
                    rows = int(client.spec(names[0])["obstacles"])
                actions = rng.uniform(-0.1, 0.1, (rows * len(refs), 2)).astype(np.float32)
                t = time.perf_counter()
                _, _, outs = client.step_many([tuple(r) for r in refs], actions)
                lat.append(time.perf_counter() - t)
                steps += 1
                for k, r in enumerate(refs):
                    o = outs[k]
                    if o["terminated"] or o["truncated"]:
                        _, r[1] = client.reset(r[0], int(rng.integers(1 << 30)))
                        r[2] = 0
                    else:
                        r[2] += 1
            except EnvOptError as e:
                kind = type(e).__name__ if type(e).__name__ != "EnvOptError" else (e.code or "EnvOptError")
                errors[kind] += 1
                said[kind] = str(e)[:300]
                if kind == "Timeout":
                    lost.append(time.time())
                if client is not None:
                    try:
                        client.close()
                    except Exception:  # noqa: BLE001 (a client of a gone daemon)
                        pass
                client = None
                time.sleep(0.5)
            if time.monotonic() - last_report >= 10.0 or time.monotonic() >= stop_at:
                row = {
                    "t": time.time(),
                    "client": name,
                    "steps": steps,
                    "p50_ms": 1e3 * float(np.median(lat)) if lat else None,
                    "p99_ms": 1e3 * p99(lat) if lat else None,
                    "errors": dict(errors),
                    "said": said,
                    "timeouts_at": lost,
                }
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                lat, lost, steps, last_report = [], [], 0, time.monotonic()
                errors, said = collections.Counter(), {}
    if client is not None:
        client.close()
    return 0


# -- child: the hostile client ------------------------------------------------------------------


def hostile(endpoint: str, out: str, seconds: float) -> int:
    import zenoh
    from envopt import protocol as P
    from envopt.client import zenoh_config

    stop_at = time.monotonic() + seconds
    ns = P.namespace_ctl("default")
    counts: collections.Counter = collections.Counter()
    lost: list[tuple[float, str]] = []
    crawl = "[offline]\nrounds = 0\nagent_max_speed = 0.0000001\nagent_pref_speed = 0.0000001\nmax_steps = 100000\n"

    def ask(s, key: str, payload: bytes, probe: str) -> "P.Frame | None":
        replies = list(s.get(key, payload=payload, timeout=15.0, congestion_control=zenoh.CongestionControl.BLOCK))
        frames = [P.decode(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
        counts[f"{probe}:replies={len(frames)}"] += 1
        if len(frames) != 1:
            lost.append((time.time(), probe))
            return None
        if frames[0].kind == "error":
            counts[f"{probe}:{frames[0].body.get('code')}"] += 1
        return frames[0]

    def frame(world: str, body: dict, arrays: dict | None = None) -> bytes:
        return P.encode(P.Frame(world, 0, 0, body, arrays or {}))

    with open(out, "a") as fh:
        while time.monotonic() < stop_at:
            try:
                s = zenoh.open(zenoh_config(endpoint))
            except zenoh.ZError:
                time.sleep(1.0)
                continue
            try:
                ask(s, ns, b"\x00\x01junk", "junk")
                good = frame("", {"kind": "hello", "client": "hostile", "capabilities": []})
                ask(s, ns, good[: len(good) // 2], "truncated")
                ask(s, ns, good[:2] + b"\x09\x00" + good[4:], "version")
                ask(s, ns, good + b"\x00" * (17 << 20), "oversized")
                ask(s, ns, frame("", {"kind": "create", "world": "h-on", "scenario": "online_continuous"}), "create")
                reset = ask(s, P.world_ctl("default", "h-on"), frame("h-on", {"kind": "reset", "seed": 1}), "reset")
                ep = reset.episode if reset is not None else 0
                nan = np.full((10, 2), np.nan, np.float32)
                step = {"kind": "step", "worlds": [{"world": "h-on", "episode": ep, "step": 0}]}
                ask(s, P.world_ctl("default", "h-on"), P.encode(P.Frame("h-on", ep, 0, step, {"actions": nan})), "nan")
                # A forged action: the key says obstacle 3, the body obstacle 4.
                forged = P.Frame("h-on", ep, 0, {"kind": "action", "obstacle": 4}, {"action": np.zeros(2, np.float32)})
                s.put(P.action_key("default", "h-on", 3), P.encode(forged))
                # Pipelined heavy steps: three offline worlds whose first step runs a navigation.
                handlers = []
                for k in range(3):
                    w = f"h-slow{k}"
                    ask(s, ns, frame("", {"kind": "create", "world": w, "scenario": "offline_grid", "config": crawl}), "create")
                    r = ask(s, P.world_ctl("default", w), frame(w, {"kind": "reset", "seed": k}), "reset")
                    ep = r.episode if r is not None else 0
                    body = {"kind": "step", "worlds": [{"world": w, "episode": ep, "step": 0}]}
                    f = P.Frame(w, ep, 0, body, {"actions": np.zeros((1, 1), np.float32)})
                    handlers.append(s.get(P.world_ctl("default", w), payload=P.encode(f), timeout=30.0))
                for h in handlers:
                    got = [r for r in h if r.ok is not None]
                    counts[f"pipelined:replies={len(got)}"] += 1
                    if len(got) != 1:
                        lost.append((time.time(), "pipelined"))
                tokens = [s.liveliness().declare_token(P.owner_token("default", f"junk{k}", "s")) for k in range(500)]
                for t in tokens:
                    t.undeclare()
                for w in ("h-on", "h-slow0", "h-slow1", "h-slow2"):
                    ask(s, P.world_ctl("default", w), frame(w, {"kind": "close"}), "close")
                ask(s, P.world_ctl("default", "h-on"), frame("h-on", {"kind": "spec"}), "closed")
            except zenoh.ZError as e:
                counts[f"zenoh:{e}"[:60]] += 1
            finally:
                s.close()
            fh.write(json.dumps({"t": time.time(), "client": "hostile", "counts": dict(counts), "lost": lost}) + "\n")
            fh.flush()
            counts, lost = collections.Counter(), []
            time.sleep(3.0)
    return 0


def rss_trend(v: list) -> dict:
    """A daemon's RSS at 2 minutes and its least-squares slope after them, from (time, KiB)."""
    t, k = np.array([a for a, _ in v], float), np.array([b for _, b in v], float)
    t, after = (t - t[0]) / 60, (t - t[0]) >= 120
    slope = float(np.polyfit(t[after], k[after], 1)[0]) if after.sum() >= 3 else None
    return {"at_2_min": float(np.interp(2.0, t, k)), "slope_kib_per_min_after_2_min": slope}


# -- the driver -----------------------------------------------------------------------------------


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def netns_up() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    subprocess.run(["ip", "netns", "delete", NETNS], capture_output=True)
    cmds = [
        ["ip", "netns", "add", NETNS],
        ["ip", "-n", NETNS, "link", "set", "lo", "up"],
        ["ip", "link", "add", VETH_ROOT, "type", "veth", "peer", "name", VETH_NS],
        ["ip", "link", "set", VETH_NS, "netns", NETNS],
        ["ip", "addr", "add", f"{ROOT_IP}/24", "dev", VETH_ROOT],
        ["ip", "-n", NETNS, "addr", "add", f"{NS_IP}/24", "dev", VETH_NS],
        ["ip", "link", "set", VETH_ROOT, "up"],
        ["ip", "-n", NETNS, "link", "set", VETH_NS, "up"],
    ]
    for c in cmds:
        if subprocess.run(c, capture_output=True).returncode != 0:
            subprocess.run(["ip", "netns", "delete", NETNS], capture_output=True)
            return False
    return True


class Soak:
    def __init__(self, a: argparse.Namespace) -> None:
        self.a = a
        self.out = pathlib.Path(a.out)
        if self.out.exists():
            shutil.rmtree(self.out)
        (self.out / "rec").mkdir(parents=True)
        self.port = free_port()
        self.netns = netns_up()
        self.listen = [f"tcp/127.0.0.1:{self.port}"] + ([f"tcp/{ROOT_IP}:{self.port}"] if self.netns else [])
        self.endpoint = self.listen[0]
        self.t0 = time.time()
        self.windows: list[tuple[float, float, str]] = []  # fault windows (start, end, what)
        self.rss: list[tuple[float, int, int]] = []  # (t, daemon incarnation, KiB)
        self.daemon: subprocess.Popen | None = None
        self.incarnation = 0
        self.stop = threading.Event()
        self.rollout = {"episodes": 0, "defaulted": 0, "errors": collections.Counter(), "seconds": []}
        self.view = {"ok": 0, "failed": 0}
        self.faults: list[dict] = []
        self.daemon_stops: list[str] = []

    def start_daemon(self) -> None:
        self.incarnation += 1
        log = open(self.out / f"daemon{self.incarnation}.log", "w")
        args = [str(BIN), "serve", *sum((["--listen", e] for e in self.listen), []), "--record", str(self.out / "rec"), "--record-max-bytes", str(200 << 20)]
        self.daemon = subprocess.Popen(args, stderr=log, stdout=log, env={**os.environ, "RUST_LOG": "info"})
        from envopt import Client

        with Client(self.endpoint, owner=False, connect_timeout=30.0) as c:
            for k in range(4):
                w = f"rt{k}"
                if w not in c.worlds():
                    c.create(w, "online_continuous", config="[online]\nmax_steps = 100000\n", mode="realtime", period_ms=50)
                c.reset(w, k)

    def stop_daemon(self) -> None:
        assert self.daemon is not None
        self.daemon.send_signal(signal.SIGTERM)
        try:
            self.daemon.wait(10)
        except subprocess.TimeoutExpired:
            self.daemon.kill()
            self.daemon.wait(5)
        self.daemon_stops.append(
            (self.out / f"daemon{self.incarnation}.log").read_text().splitlines()[-1] if (self.out / f"daemon{self.incarnation}.log").exists() else ""
        )

    def sample_rss(self) -> None:
        while not self.stop.wait(10.0):
            d = self.daemon
            try:
                for line in pathlib.Path(f"/proc/{d.pid}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        self.rss.append((time.time() - self.t0, self.incarnation, int(line.split()[1])))
            except (FileNotFoundError, AttributeError):
                pass

    def run_rollout(self) -> None:
        sys.path.insert(0, str(REPO / "tests"))
        from envopt import DaemonUnavailable, EnvOptError
        from envopt.rollout import Launcher

        from conftest import online_spec, random_policy_file  # noqa: PLC0415 (the tests' helpers)

        policy = random_policy_file(self.out / "policy.npz", online_spec(self.endpoint, 4), seed=1)
        self.launcher = Launcher(str(policy), 4, self.endpoint, deadline_ms=500, config="max_steps = 200\n", world="soak-ls")
        seed = 0
        while not self.stop.is_set():
            t = time.monotonic()
            try:
                row = self.launcher.episode(seed, timeout=180.0)
                self.rollout["episodes"] += 1
                self.rollout["defaulted"] += int(row.get("defaulted", 0) or 0)
                self.rollout["seconds"].append(time.monotonic() - t)
            except DaemonUnavailable:
                self.rollout["errors"]["DaemonUnavailable"] += 1
                try:
                    self.launcher.recover(120.0)
                except EnvOptError as e:
                    self.rollout["errors"][f"recover:{type(e).__name__}"] += 1
            except EnvOptError as e:
                self.rollout["errors"][type(e).__name__] += 1
            seed += 1
        self.launcher.close()

    def poll_view(self, port: int) -> None:
        while not self.stop.wait(30.0):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
                    self.view["ok" if r.status == 200 else "failed"] += 1
            except OSError:
                self.view["failed"] += 1

    def fault(self, k: int, learners: dict) -> None:
        what = ["kill_worker", "stop_learner", "restart_daemon", "link_down"][k % 4]
        start = time.time()
        if what == "kill_worker":
            j = (k // 4) % 4
            self.launcher.workers[j].kill()
            time.sleep(10.0)
            self.launcher.restart_worker(j)
        elif what == "stop_learner":
            p = learners["a"]
            p.send_signal(signal.SIGSTOP)
            time.sleep(20.0)
            p.send_signal(signal.SIGCONT)
        elif what == "restart_daemon":
            self.stop_daemon()
            self.start_daemon()
        elif what == "link_down":
            if not self.netns:
                what = "link_down (skipped: no network namespaces)"
            else:
                subprocess.run(["ip", "link", "set", VETH_ROOT, "down"], check=True)
                time.sleep(15.0)
                subprocess.run(["ip", "link", "set", VETH_ROOT, "up"], check=True)
        end = time.time()
        # Requests may go unanswered while the daemon restarts, and a stopped learner's own
        # requests (or the link's) time out after it: the window extends by the client timeout.
        self.windows.append((start, end + 20.0, what))
        self.faults.append({"at_s": round(start - self.t0, 1), "what": what, "seconds": round(end - start, 1)})
        print(f"[{(start - self.t0) / 60:5.1f} min] fault: {what} ({end - start:.1f} s)", flush=True)

    def explained(self, t: float, client: str) -> bool:
        for start, end, what in self.windows:
            if start <= t <= end and (
                what == "restart_daemon" or (what == "stop_learner" and client == "learner-a") or (what.startswith("link_down") and client == "learner-b")
            ):
                return True
        return False

    def run(self) -> dict:
        seconds = self.a.minutes * 60.0
        self.start_daemon()
        threads = [threading.Thread(target=self.sample_rss, daemon=True), threading.Thread(target=self.run_rollout, daemon=True)]
        for t in threads:
            t.start()
        py = sys.executable
        me = str(pathlib.Path(__file__).resolve())
        stats = self.out / "clients.jsonl"
        learners = {
            "a": subprocess.Popen([py, me, "learner", self.endpoint, "learner-a", "8", str(stats), str(seconds)]),
            "b": subprocess.Popen(
                (["ip", "netns", "exec", NETNS] if self.netns else [])
                + [py, me, "learner", f"tcp/{ROOT_IP}:{self.port}" if self.netns else self.endpoint, "learner-b", "8", str(stats), str(seconds)]
            ),
        }
        hostile_p = subprocess.Popen([py, me, "hostile", self.endpoint, str(stats), str(seconds)])
        view_port = free_port()
        view = subprocess.Popen(
            [py, "-m", "envopt.view", "--endpoint", self.endpoint, "--port", str(view_port)], stdout=subprocess.DEVNULL, stderr=open(self.out / "view.log", "w")
        )
        threading.Thread(target=self.poll_view, args=(view_port,), daemon=True).start()
        deadline = self.t0 + seconds
        k = 0
        while time.time() + self.a.fault_every_s < deadline:
            time.sleep(self.a.fault_every_s)
            self.fault(k, learners)
            k += 1
        time.sleep(max(deadline - time.time(), 0.0))
        for p in [*learners.values(), hostile_p]:
            try:
                p.wait(60)
            except subprocess.TimeoutExpired:
                p.kill()
        self.stop.set()
        for t in threads:
            t.join(200)
        view.terminate()
        view.wait(10)
        self.stop_daemon()
        if self.netns:
            subprocess.run(["ip", "netns", "delete", NETNS], capture_output=True)
        return self.report(stats)

    def report(self, stats: pathlib.Path) -> dict:
        rows = [json.loads(x) for x in stats.read_text().splitlines() if x.strip()]
        errors: dict = collections.defaultdict(collections.Counter)
        said: dict = collections.defaultdict(dict)
        lost: dict = collections.Counter()
        p99_by: dict = collections.defaultdict(list)
        for r in rows:
            c = r["client"]
            if c == "hostile":
                for key, n in r["counts"].items():
                    errors[c][key] += n
                for t, probe in r["lost"]:
                    if not self.explained(t, c):
                        lost[f"hostile:{probe}"] += 1
                continue
            for kind, n in r["errors"].items():
                errors[c][kind] += n
            said[c].update(r.get("said", {}))
            for t in r["timeouts_at"]:
                if not self.explained(t, c):
                    lost[c] += 1
            if r["p99_ms"] is not None:
                p99_by[(c, int((r["t"] - self.t0) // 300))].append(r["p99_ms"])
        replayed = {"ok": 0, "failed": []}
        for f in sorted((self.out / "rec").glob("*.eorec")):
            r = subprocess.run([str(BIN), "replay", str(f)], capture_output=True, text=True, timeout=300)
            if r.returncode == 0:
                replayed["ok"] += 1
            else:
                replayed["failed"].append(f"{f.name}: {r.stderr.strip()[:200]}")
        partial = [f.name for f in (self.out / "rec").glob("*.partial")]
        rss_by: dict = collections.defaultdict(list)
        for t, inc, kib in self.rss:
            rss_by[inc].append((t, kib))
        report = {
            "minutes": self.a.minutes,
            "network_namespace": self.netns,
            "faults": self.faults,
            "errors_by_client": {c: dict(v) for c, v in errors.items()},
            "error_messages": {c: dict(v) for c, v in said.items()},
            "replies_lost": dict(lost),
            "replies_lost_total": sum(lost.values()),
            "p99_ms_by_client_per_5_min": {f"{c}@{w * 5}-{w * 5 + 5}min": round(max(v), 2) for (c, w), v in sorted(p99_by.items())},
            "rss_kib_by_daemon": {
                str(inc): {
                    "first": v[0][1],
                    "after_warmup_min": min(k for t, k in v[len(v) // 10 :]),
                    "last": v[-1][1],
                    "max": max(k for _, k in v),
                    "samples": len(v),
                    "lived_min": round((v[-1][0] - v[0][0]) / 60, 1),
                    **rss_trend(v),
                }
                for inc, v in rss_by.items()
                if v
            },
            "rss_samples": self.rss,
            "rollout": {
                **{k: v for k, v in self.rollout.items() if k != "seconds"},
                "errors": dict(self.rollout["errors"]),
                "episode_s_p50": float(np.median(self.rollout["seconds"])) if self.rollout["seconds"] else None,
            },
            "view": self.view,
            "recordings_replayed": replayed["ok"],
            "recordings_failed": replayed["failed"],
            "partial_files_left": partial,
            "daemon_stop_lines": self.daemon_stops,
        }
        (self.out / "report.json").write_text(json.dumps(report, indent=1))
        md = [
            f"# Soak: {self.a.minutes} min",
            "",
            f"- replies lost: **{report['replies_lost_total']}** {report['replies_lost']}",
            f"- recordings replayed: {replayed['ok']}, failed: {len(replayed['failed'])}, partial files left: {len(partial)}",
        ]
        md += [
            f"- faults: {len(self.faults)} ({', '.join(f['what'] for f in self.faults)})",
            f"- rollout: {report['rollout']}",
            f"- view: {self.view}",
            "",
            "## Errors by client",
            "",
        ]
        md += [f"- {c}: {dict(v)}" for c, v in errors.items()]
        md += ["", "Last message of each kind:", ""] + [f"- {c} {k}: {m}" for c, v in said.items() for k, m in v.items()]
        md += ["", "## Daemon RSS (KiB)", ""] + [f"- daemon {inc}: {v}" for inc, v in report["rss_kib_by_daemon"].items()]
        md += ["", "## p99 step latency per client per 5 minutes (ms)", ""] + [f"- {k}: {v}" for k, v in report["p99_ms_by_client_per_5_min"].items()]
        (self.out / "report.md").write_text("\n".join(md) + "\n")
        print("\n".join(md))
        return report


def main(argv: list[str]) -> int:
    if argv[1:2] == ["learner"]:
        return learner(argv[2], argv[3], int(argv[4]), argv[5], float(argv[6]))
    if argv[1:2] == ["hostile"]:
        return hostile(argv[2], argv[3], float(argv[4]))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--fault-every-s", type=float, default=180.0)
    p.add_argument("--out", default="runs/soak")
    a = p.parse_args(argv[1:])
    report = Soak(a).run()
    return 0 if report["replies_lost_total"] == 0 and not report["recordings_failed"] and not report["partial_files_left"] else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
