"""Many hosts on one machine: network namespaces joined by veth pairs, every process of a
namespace a separate host as far as zenoh can tell.

    envopt-d<k> 10.201.0.2  the daemon, its own router, listening on tcp/10.201.0.2:7447
        | veth 10.201.0.0/24
    envopt-r<k> 10.201.0.1 / 10.201.1.1 / 10.201.2.1 / 10.201.3.1  a second zenoh router
        |                 \\                 \\             (router.py), connected to the daemon
        | 10.201.1.0/24    \\ 10.201.2.0/24   \\ 10.201.3.0/24
    envopt-l<k> 10.201.1.2   envopt-w<k> 10.201.2.2   envopt-v<k> 10.201.3.2
    the learner              the obstacle workers     a second workers' host

No IP forwarding: the learner and the workers reach the daemon only through the router's zenoh
routing. Needs root and ``ip netns``; skipped with the reason otherwise. Every namespace (and
with it every veth) is deleted at the end, failed test or not, and leftovers of an earlier
crashed run with the same names are deleted first.
"""

import json
import os
import pathlib
import pickle
import queue
import shutil
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest
from envopt.policy import PolicyFile

from conftest import BIN, PY, online_spec, printed_worker_commands, random_policy_file, rollout_argv
from test_message_passing import compare

HERE = pathlib.Path(__file__).resolve().parent
TAG = str(os.getpid() % 100_000)
NS = {role: f"envopt-{letter}{TAG}" for role, letter in (("daemon", "d"), ("router", "r"), ("learner", "l"), ("workers", "w"), ("workers2", "v"))}
# (router end, other end, other namespace, subnet): veth names stay under 15 characters.
LINKS = [
    (f"evd{TAG}r", f"evd{TAG}x", "daemon", 0),
    (f"evl{TAG}r", f"evl{TAG}x", "learner", 1),
    (f"evw{TAG}r", f"evw{TAG}x", "workers", 2),
    (f"evv{TAG}r", f"evv{TAG}x", "workers2", 3),
]
DAEMON_EP = "tcp/10.201.0.2:7447"
LEARNER_EP = "tcp/10.201.1.1:7447"
WORKER_EP = "tcp/10.201.2.1:7447"
WORKER2_EP = "tcp/10.201.3.1:7447"


def _unavailable() -> str | None:
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"envopt-probe{TAG}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True, timeout=10)
    return None


REASON = _unavailable()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"multi-host tests skipped: {REASON}")


def ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


def in_ns(role: str, argv: list[str]) -> list[str]:
    return ["ip", "netns", "exec", NS[role], *argv]


class Net:
    """The namespaces and their processes; :meth:`close` removes everything."""

    def __init__(self, tmp: pathlib.Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.delete_namespaces()
        for name in NS.values():
            ip("netns", "add", name)
            ip("-n", name, "link", "set", "lo", "up")
        for router_end, other_end, role, subnet in LINKS:
            ip("link", "add", router_end, "type", "veth", "peer", "name", other_end)
            ip("link", "set", router_end, "netns", NS["router"])
            ip("link", "set", other_end, "netns", NS[role])
            ip("-n", NS["router"], "addr", "add", f"10.201.{subnet}.1/24", "dev", router_end)
            ip("-n", NS[role], "addr", "add", f"10.201.{subnet}.2/24", "dev", other_end)
            ip("-n", NS["router"], "link", "set", router_end, "up")
            ip("-n", NS[role], "link", "set", other_end, "up")

    def start(self, role: str, argv: list[str], log: str, ready: str | None = None, timeout: float = 20.0) -> subprocess.Popen:
        """Starts ``argv`` in ``role``'s namespace, stdout and stderr to ``tmp/log``; with
        ``ready``, waits for that line on stdout first."""
        out = open(self.tmp / log, "w")
        p = subprocess.Popen(in_ns(role, argv), stdout=subprocess.PIPE if ready else out, stderr=out, text=True)
        self.procs.append(p)
        if ready:
            lines: queue.SimpleQueue = queue.SimpleQueue()
            threading.Thread(target=lambda: [lines.put(x) for x in p.stdout], daemon=True).start()
            deadline = time.monotonic() + timeout
            while True:
                try:
                    line = lines.get(timeout=max(deadline - time.monotonic(), 0.05))
                except queue.Empty:
                    raise TimeoutError(f"{argv[:3]} in {NS[role]}: no {ready!r} within {timeout} s ({(self.tmp / log).read_text()[-500:]})") from None
                if ready in line:
                    break
        return p

    def link(self, role: str, up: bool) -> None:
        """Takes the veth between the router and ``role`` down or up (the router's end)."""
        end = next(r for r, _, other, _ in LINKS if other == role)
        ip("-n", NS["router"], "link", "set", end, "up" if up else "down")

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
        self.delete_namespaces()

    @staticmethod
    def delete_namespaces() -> None:
        for name in NS.values():
            subprocess.run(["ip", "netns", "delete", name], capture_output=True, timeout=10)


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    if not BIN.exists():
        pytest.fail(f"no envopt binary at {BIN}: make build")
    n = Net(tmp_path_factory.mktemp("netns"))
    try:
        n.start("daemon", [str(BIN), "serve", "--listen", DAEMON_EP, "--no-state"], "daemon.log")
        n.start("router", [PY, str(HERE / "router.py"), f"{LEARNER_EP},{WORKER_EP},{WORKER2_EP}", DAEMON_EP], "router.log", ready="ready")
        yield n
    finally:
        n.close()
    leftover = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10).stdout
    assert not any(name in leftover for name in NS.values()), f"namespaces left behind: {leftover}"


def run(role: str, argv: list[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(in_ns(role, argv), capture_output=True, text=True, timeout=timeout)


def test_the_hosts_reach_the_daemon_only_through_the_router(net):
    """The learner's namespace has no route to the daemon's address, yet a client there creates
    and lists worlds through the router."""
    ping = run("learner", ["ip", "route", "get", "10.201.0.2"], timeout=10)
    assert ping.returncode != 0, f"the learner has a route to the daemon: {ping.stdout}"
    code = (
        "from envopt import Client\n"
        f"with Client({LEARNER_EP!r}, connect_timeout=20.0) as c:\n"
        "    c.create('mh-probe', 'online_continuous', '[online]\\nobstacles = 2\\n')\n"
        "    print(c.worlds())\n"
        "    c.close_world('mh-probe')\n"
    )
    out = run("learner", [PY, "-c", code], timeout=60)
    assert out.returncode == 0 and "mh-probe" in out.stdout, out.stderr


def test_a_decentralized_rollout_across_hosts(net, daemon, tmp_path):
    """The launcher in the learner's namespace, one worker process per obstacle in the workers'
    namespace, the daemon in a third, every message through the router: the episodes run in
    lockstep and no decision is defaulted."""
    policy = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, 3), seed=5)
    argv = rollout_argv(policy, 3, "--episodes", "2", "--max-steps", "40")
    argv += ["--endpoint", LEARNER_EP, "--world", "mh-ro", "--external-workers", "--start-timeout-s", "90", "--out", str(tmp_path / "o")]
    launcher = subprocess.Popen(in_ns("learner", argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = []
    try:
        commands = printed_worker_commands(launcher, 3, timeout=90)
        for c in commands:
            c[c.index("--endpoint") + 1] = WORKER_EP  # the workers' host reaches the router there
        workers = [subprocess.Popen(in_ns("workers", [PY, *c[1:]]), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) for c in commands]
        out, _ = launcher.communicate(timeout=240)
        assert launcher.returncode == 0, out
    finally:
        for p in [launcher, *workers]:
            if p.poll() is None:
                p.terminate()
                p.wait(10)
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["episodes"]["3"]["learned"]
    assert [r["seed"] for r in rows] == [1_000_000, 1_000_001] and all(r["defaulted"] == 0 for r in rows), rows
    reports = [json.loads(p.stdout.read().strip().splitlines()[-1]) for p in workers]
    assert all(r["actions"] >= 40 and r["world"] == "mh-ro" for r in reports), reports


def printed_commands(log: pathlib.Path, launcher: subprocess.Popen, count: int, timeout: float) -> list[list[str]]:
    """The first ``count`` worker command lines an ``--external-workers`` launcher wrote to its
    stderr file ``log`` (kept whole for the failure messages), split as a shell would."""
    import shlex

    deadline = time.monotonic() + timeout
    while True:
        commands = [shlex.split(x.strip()) for x in log.read_text().splitlines() if "envopt.worker" in x]
        if len(commands) >= count:
            return commands[:count]
        if launcher.poll() is not None or time.monotonic() > deadline:
            raise TimeoutError(f"{len(commands)} of {count} worker command lines within {timeout} s: {log.read_text()[-2000:]}")
        time.sleep(0.1)


def test_two_layer_hosts_in_two_namespaces_act_as_the_centralized_forward_pass(net, daemon, tmp_path):
    """K = 2, ten obstacles in lockstep served by two worker hosts (obstacles 0-4 and 5-9), each
    in a namespace of its own behind the router; the launcher and a monitor in the learner's.
    Every decision equals PolicyFile.act within 1e-5, no listed neighbour's message is missing,
    nothing is defaulted, and each host heard messages from the other's namespace (received −
    local > 0 on both): the rounds cross hosts through the router."""
    m, world, max_steps = 10, "mh-k2", 60
    apart = run("workers2", ["ip", "route", "get", "10.201.2.2"], timeout=10)
    assert apart.returncode != 0, f"the second workers' host has a route to the first: {apart.stdout}"
    path = random_policy_file(tmp_path / "p.npz", online_spec(daemon.endpoint, m), seed=2, layers=2)
    policy = PolicyFile.load(path)
    recorded = tmp_path / "monitor.pickle"
    monitor = net.start("learner", [PY, str(HERE / "monitor.py"), LEARNER_EP, world, str(recorded)], "k2-monitor.log", ready="ready", timeout=60)
    argv = rollout_argv(path, m, "--episodes", "1", "--max-steps", str(max_steps), "--obstacles-per-worker", "5", "--deadline-ms", "5000")
    argv += ["--endpoint", LEARNER_EP, "--world", world, "--external-workers", "--start-timeout-s", "90", "--out", str(tmp_path / "o")]
    log = tmp_path / "launcher.log"
    with open(log, "w") as err:
        launcher = subprocess.Popen(in_ns("learner", argv), stdout=subprocess.PIPE, stderr=err, text=True)
    hosts: list[subprocess.Popen] = []
    try:
        commands = printed_commands(log, launcher, 2, timeout=90)
        assert [c[c.index("--obstacles") + 1] for c in commands] == ["0-4", "5-9"], commands
        for k, (c, role, ep) in enumerate(zip(commands, ("workers", "workers2"), (WORKER_EP, WORKER2_EP), strict=True)):
            c[c.index("--endpoint") + 1] = ep  # each host reaches the router on its own link
            with open(tmp_path / f"host{k}.log", "w") as host_err:
                hosts.append(subprocess.Popen(in_ns(role, [PY, *c[1:]]), stdout=subprocess.PIPE, stderr=host_err, text=True))
        out, _ = launcher.communicate(timeout=240)
        assert launcher.returncode == 0, out + log.read_text()[-2000:]
    finally:
        for p in [launcher, monitor, *hosts]:
            if p.poll() is None:
                p.terminate()
        outputs = [p.communicate(timeout=20)[0] for p in hosts]
        monitor.wait(20)
    row = json.loads((tmp_path / "o" / "results.json").read_text())["episodes"][str(m)]["learned"][0]
    assert row["defaulted_by_obstacle"] == [0] * m and row["late"] == 0, row
    seen = pickle.loads(recorded.read_bytes())
    worst, steps, _ = compare(policy, types.SimpleNamespace(**seen), m)
    print(f"decision steps compared: {steps}, worst |worker - centralized|: {worst:.2e}")
    assert steps >= max_steps // policy.action_repeat - 1, steps
    assert worst <= 1e-5, worst
    by_host = [[json.loads(x) for x in o.strip().splitlines()] for o in outputs]
    logs = [(tmp_path / f"host{k}.log").read_text()[-1000:] for k in range(2)]
    assert [sorted(r["worker"] for r in h) for h in by_host] == [list(range(5)), list(range(5, 10))], logs
    lines = [r for h in by_host for r in h]
    assert all(r["host_obstacles"] == 5 for r in lines), lines
    assert sum(r["expected_messages"] for r in lines) > 0, "obstacles must have had neighbours"
    assert all(r["missing_messages"] == 0 for r in lines), lines
    crossed = [sum(r["messages_received"] - r["messages_local"] for r in h) for h in by_host]
    print(f"messages from the other host's namespace: {crossed}; handed over within a host: {[sum(r['messages_local'] for r in h) for h in by_host]}")
    assert all(c > 0 for c in crossed), (crossed, lines)


def test_a_short_training_across_hosts(net, tmp_path):
    """PPO in the learner's namespace against the daemon behind the router: a checkpoint."""
    argv = [PY, "-m", "envopt.train", "--scenario", "online", "--obstacles", "3", "--frames", "160", "--worlds", "2"]
    argv += ["--steps-per-batch", "40", "--minibatch", "40", "--epochs", "1", "--hidden", "8", "--endpoint", LEARNER_EP]
    argv += ["--out", str(tmp_path / "t"), "--no-progress"]
    out = run("learner", argv, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "t" / "checkpoint.pt").exists() and "trained 160 frames" in out.stdout, out.stdout


def test_a_link_outage_is_a_typed_error_and_the_world_carries_on_intact(net, daemon, tmp_path):
    """The learner's link goes down for 3 s while it steps a world: its requests fail with a
    typed error (no hang, no crash), and once the link is back it carries on. The world's state
    after all its steps is the state a loopback run reaches with the same seed and as many
    steps: nothing was applied twice or lost."""
    record = tmp_path / "stepper.json"
    stepper = net.start("learner", [PY, str(HERE / "stepper.py"), LEARNER_EP, "mh-link", "7", "14", "150", str(record)], "stepper.log")
    time.sleep(4.0)
    net.link("learner", up=False)
    try:
        time.sleep(3.0)
    finally:
        net.link("learner", up=True)
    assert stepper.wait(60) == 0, (net.tmp / "stepper.log").read_text()[-2000:]
    r = json.loads(record.read_text())
    print("stepper:", {k: r[k] for k in ("ok_before", "ok_after", "errors", "step")})
    assert r["ok_before"] > 0 and r["ok_after"] > 0, r
    assert r["errors"] and set(r["errors"]) <= {"Timeout", "DaemonUnavailable"}, r["errors"]
    from envopt import Client
    from stepper import CONFIG

    with Client(daemon.endpoint) as c:
        spec = c.create("mh-ref", "online_continuous", CONFIG)
        _, episode = c.reset("mh-ref", 7)
        zeros = np.zeros((int(spec["obstacles"]), 2), np.float32)
        for k in range(r["step"]):
            c.step("mh-ref", episode, k, zeros)
        ref = c.state("mh-ref")
    assert ref.step == r["step"]
    assert np.array_equal(ref.agents, np.asarray(r["agents"], np.float32)), "the agents differ from the loopback run"
    assert np.array_equal(ref.obstacles, np.asarray(r["obstacles"], np.float32)), "the obstacles differ from the loopback run"


def test_mutual_tls_across_hosts_hop_by_hop(net, tmp_path):
    """A TLS daemon in the daemon's namespace and a TLS router in the router's, each with its
    own certificate from the test's CA; the router connects to the daemon with its own client
    certificate. The learner, two hops away, works with a certificate of that CA, and is kept
    out with one from another CA or with plain TCP."""
    sys.path.insert(0, str(HERE.parent / "security"))
    import certs
    from envopt.acl import client_config

    pki = certs.make_pki(tmp_path / "pki")
    router_cert = certs.make_leaf(pki.folder, pki.ca, "envopt-router", "DNS:envopt-router,IP:10.201.1.1,IP:10.201.2.1")
    daemon_ep, router_ep = "tls/10.201.0.2:7448", "tls/10.201.1.1:7448"
    tls = {"root_ca_certificate": str(pki.ca.cert), "enable_mtls": True}
    daemon_conf = {"transport": {"link": {"tls": {**tls, "listen_certificate": str(pki.daemon.cert), "listen_private_key": str(pki.daemon.key)}}}}
    router_tls = {**tls, "listen_certificate": str(router_cert.cert), "listen_private_key": str(router_cert.key)}
    router_conf = {"transport": {"link": {"tls": {**router_tls, "connect_certificate": str(router_cert.cert), "connect_private_key": str(router_cert.key)}}}}
    files = {}
    for name, conf in [("daemon", daemon_conf), ("router", router_conf)]:
        files[name] = tmp_path / f"{name}.json5"
        files[name].write_text(json.dumps(conf))
    for name, pair in [("learner", pki.client("learner")), ("rogue", pki.rogue("learner"))]:
        files[name] = tmp_path / f"{name}.json5"
        files[name].write_text(json.dumps(client_config(str(pki.ca.cert), str(pair.cert), str(pair.key))))
    d = net.start("daemon", [str(BIN), "serve", "--listen", daemon_ep, "--zenoh-config", str(files["daemon"]), "--no-state"], "tls-daemon.log")
    r = net.start("router", [PY, str(HERE / "router.py"), router_ep, daemon_ep, str(files["router"])], "tls-router.log", ready="ready")
    try:
        code = (
            "import sys\n"
            "from envopt import Client, DaemonUnavailable\n"
            "ep, conf = sys.argv[1], sys.argv[2] or None\n"
            "try:\n"
            "    c = Client(ep, connect_timeout=float(sys.argv[3]), zenoh_config=conf)\n"
            "except DaemonUnavailable as e:\n"
            "    print('refused:', e)\n"
            "    sys.exit(3)\n"
            "c.create('mh-tls', 'online_continuous', '[online]\\nobstacles = 2\\n')\n"
            "obs, ep_id = c.reset('mh-tls', 1)\n"
            "import numpy as np\n"
            "c.step('mh-tls', ep_id, 0, np.zeros((obs.shape[0], 2), np.float32))\n"
            "print(c.worlds())\n"
            "c.close_world('mh-tls')\n"
        )
        ok = run("learner", [PY, "-c", code, router_ep, str(files["learner"]), "30"], timeout=90)
        assert ok.returncode == 0 and "mh-tls" in ok.stdout, ok.stdout + ok.stderr[-2000:]
        for ep, conf in [(router_ep, str(files["rogue"])), (router_ep.replace("tls/", "tcp/"), "")]:
            out = run("learner", [PY, "-c", code, ep, conf, "3"], timeout=60)
            assert out.returncode == 3 and "refused: no envopt daemon" in out.stdout, (ep, out.stdout, out.stderr[-1000:])
    finally:
        for p in (r, d):
            p.terminate()
            p.wait(10)


def test_the_live_view_follows_a_remote_daemons_world(net, tmp_path):
    """``python -m envopt.view`` in the learner's namespace, the daemon two hops away behind the
    router (serving ``--no-state``, so the view asks for the states): the page's data shows the
    world a stepper in the workers' namespace moves, with its bounds, step after step."""
    net.start("learner", [PY, "-m", "envopt.view", "--endpoint", LEARNER_EP, "--port", "18047", "--connect-timeout", "20"], "view.log", ready="http://")
    net.start("workers", [PY, str(HERE / "stepper.py"), WORKER_EP, "mh-view", "3", "40", "5000", str(tmp_path / "stepper.json")], "stepper.log")
    probe = (
        "import json, time, urllib.request\n"
        "deadline, first = time.monotonic() + 60, None\n"
        "while time.monotonic() < deadline:\n"
        "    with urllib.request.urlopen('http://127.0.0.1:18047/state.json', timeout=5) as r:\n"
        "        w = {m['world']: m for m in json.load(r)['worlds']}.get('mh-view')\n"
        "    if w and w['step'] > 0 and w['bounds']:\n"
        "        if first is None:\n"
        "            first = w['step']\n"
        "        elif w['step'] > first:\n"
        "            print(json.dumps({'first': first, 'later': w['step'], 'bounds': w['bounds'], 'obstacles': len(w['obstacles'])}))\n"
        "            break\n"
        "    time.sleep(0.3)\n"
    )
    out = run("learner", [PY, "-c", probe], timeout=90)
    assert out.returncode == 0 and out.stdout.strip(), (out.stderr, (net.tmp / "view.log").read_text()[-1500:])
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["later"] > seen["first"] > 0 and seen["obstacles"] == 3 and len(seen["bounds"]) == 4, seen
