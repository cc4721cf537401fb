"""TLS, mutual TLS and zenoh's access control on loopback, with certificates made by the test.

The daemon is started with ``--zenoh-config``, the way a user configures TLS and ACL. Every
client is a real zenoh session over a real socket. Its certificate, signed by the test's CA or
by a rogue one, is its identity; the ACL goes by certificate common name
(``envopt.acl``). "The daemon never saw it" is checked on what the daemon did: its shutdown
counters, the world list, and which obstacles the lockstep episode summary says were defaulted.
"""

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import certs
import numpy as np
import pytest
import zenoh
from envopt import Client, DaemonUnavailable
from envopt import protocol as P
from envopt.acl import access_control, client_config, daemon_config
from envopt.daemon import SpawnedDaemon, free_endpoint

from conftest import BIN, wait_for

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not on this machine")
ROUTER = Path(__file__).resolve().parents[1] / "multihost" / "router.py"
SHORT = "[online]\nobstacles = 2\nmax_steps = 30\n"


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/", "tls/")


def write(path: Path, conf: dict) -> Path:
    path.write_text(json.dumps(conf, indent=1))
    return path


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return certs.make_pki(tmp_path_factory.mktemp("pki"))


def client_file(pki: certs.Pki, cn: str, rogue: bool = False) -> Path:
    pair = pki.rogue(cn) if rogue else pki.client(cn)
    return write(pki.folder / f"client-{cn}{'-rogue' if rogue else ''}.json5", client_config(str(pki.ca.cert), str(pair.cert), str(pair.key)))


def tls_daemon(conf: Path, endpoint: str, log: Path, ready_as: Path, *args: str) -> SpawnedDaemon:
    """``envopt serve --zenoh-config FILE`` on a TLS endpoint, ready once a client with the zenoh
    file ``ready_as`` is through the hello; its stderr in ``log``."""
    d = SpawnedDaemon("--zenoh-config", str(conf), *args, binary=BIN, endpoint=endpoint, log=log)
    d.log = log
    try:
        d.wait_ready(zenoh_config=ready_as)
    except BaseException:
        d.stop()
        raise
    return d


def stopped_log(d: SpawnedDaemon) -> str:
    """SIGTERM; the daemon's log (its shutdown counters are in it), without colours."""
    d.stop(timeout=10)
    return re.sub(r"\x1b\[[0-9;]*m", "", d.log.read_text())


def counter(log: str, name: str) -> int:
    m = re.search(rf"\b{name}=(\d+)", log)
    assert m, f"no {name} in the daemon's log:\n{log[-2000:]}"
    return int(m.group(1))


def test_mutual_tls_lets_a_certified_client_in_and_keeps_every_other_out(pki, tmp_path):
    ep = tls_endpoint()
    tls = {"root_ca_certificate": str(pki.ca.cert), "listen_certificate": str(pki.daemon.cert), "listen_private_key": str(pki.daemon.key), "enable_mtls": True}
    conf = {"listen": {"endpoints": [ep]}, "transport": {"link": {"tls": tls}}}
    learner = client_file(pki, "learner")
    d = tls_daemon(write(tmp_path / "daemon.json5", conf), ep, tmp_path / "daemon.log", learner)
    try:
        with Client(ep, zenoh_config=learner) as c:
            c.create("w", "online_continuous", SHORT)
            obs, episode = c.reset("w", 3)
            _, rewards, _ = c.step("w", episode, 0, np.zeros((obs.shape[0], 2), np.float32))
            assert rewards.shape[0] == obs.shape[0]
        only_ca = write(tmp_path / "only-ca.json5", {"transport": {"link": {"tls": {"root_ca_certificate": str(pki.ca.cert)}}}})
        for name, endpoint, file in [
            ("a certificate from another CA", ep, client_file(pki, "learner", rogue=True)),
            ("no client certificate", ep, only_ca),
            ("plain TCP to the TLS port", ep.replace("tls/", "tcp/"), None),
        ]:
            t = time.monotonic()
            with pytest.raises(DaemonUnavailable, match="no envopt daemon"):
                Client(endpoint, connect_timeout=2.0, zenoh_config=file, owner=False)
            assert time.monotonic() - t < 10, f"{name}: refused, but not promptly"
    finally:
        log = stopped_log(d)
    assert "UnknownCA" in log or "CertificateRequired" in log or "certificate" in log.lower(), log[-2000:]


def test_the_client_refuses_a_daemon_whose_certificate_its_ca_did_not_sign(pki, tmp_path):
    """A spoofing router with a certificate for the daemon's name and address, signed by a CA
    the client does not trust: the client's session does not open. The same router is reached
    by a client that trusts its CA (the control)."""
    ep = tls_endpoint()
    fake = certs.make_leaf(pki.folder / "rogue", pki.rogue_ca, certs.DAEMON_CN, certs.DAEMON_NAMES, client=False)
    fake_conf = write(tmp_path / "fake.json5", {"transport": {"link": {"tls": {"listen_certificate": str(fake.cert), "listen_private_key": str(fake.key)}}}})
    router = subprocess.Popen([sys.executable, str(ROUTER), ep, "", str(fake_conf)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert router.stdout.readline().strip() == "ready"

        def session(ca: Path) -> zenoh.Session:
            from envopt.client import zenoh_config

            return zenoh.open(zenoh_config(ep, write(tmp_path / f"trust-{ca.stem}.json5", {"transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}}})))

        wait_for(lambda: session(pki.rogue_ca.cert).close() is None, 20.0, "the fake router, for a client that trusts its CA")
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            session(pki.ca.cert)
        with pytest.raises(DaemonUnavailable):
            Client(ep, connect_timeout=2.0, zenoh_config=client_file(pki, "learner"), owner=False)
    finally:
        router.terminate()
        router.wait(10)


# -- access control ---------------------------------------------------------------------------


def with_admin(acl: dict) -> None:
    """Adds the test's own observer, beyond the three roles (common name ``admin``): it may ask
    anything anywhere, to check what the daemon did with what the roles sent."""
    acl["rules"].append(
        {
            "id": "admin",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": ["query", "reply", "liveliness_query", "liveliness_token"],
            "key_exprs": ["envopt/**"],
        }
    )
    acl["subjects"].append({"id": "admin", "cert_common_names": ["admin"]})
    acl["policies"].append({"id": "admin-policy", "rules": ["admin"], "subjects": ["admin"]})


@pytest.fixture
def acl_daemon(pki, tmp_path):
    """A lockstep daemon (200 ms deadline) serving namespaces ``default`` and ``other``, mutual
    TLS and the ACL of one learner, the workers of obstacles 0 and 1 of ``w0`` and a monitor."""
    ep = tls_endpoint()
    acl = access_control("default", learners=["learner"], workers=[("w0", 0, "worker-w0-0"), ("w0", 1, "worker-w0-1")], monitors=["monitor"])
    with_admin(acl)
    conf = daemon_config(acl, [ep], str(pki.ca.cert), str(pki.daemon.cert), str(pki.daemon.key))
    files = {cn: client_file(pki, cn) for cn in ("learner", "worker-w0-0", "worker-w0-1", "monitor", "admin")}
    d = tls_daemon(
        write(tmp_path / "acl.json5", conf), ep, tmp_path / "daemon.log", files["learner"],
        "--namespace", "default", "--namespace", "other", "--mode", "lockstep", "--deadline-ms", "200",
    )  # fmt: skip
    d.files = files
    yield d
    d.stop()


def raw_session(d, cn: str) -> zenoh.Session:
    from envopt.client import zenoh_config

    return zenoh.open(zenoh_config(d.endpoint, d.files[cn]))


def refused(session: zenoh.Session, key: str, frame: P.Frame) -> bool:
    """Whether a query completes without any reply (what a refused query looks like)."""
    replies = list(session.get(key, payload=P.encode(frame), timeout=3.0))
    return replies == []


def test_each_role_is_refused_what_its_rules_do_not_allow(acl_daemon):
    d = acl_daemon
    with Client(d.endpoint, zenoh_config=d.files["learner"], owner="learner") as learner:
        learner.create("w0", "online_continuous", SHORT)
        # The learner's rules are for its namespace only.
        with pytest.raises(DaemonUnavailable, match="namespace 'other'.*access control"):
            Client(d.endpoint, "other", connect_timeout=3.0, zenoh_config=d.files["learner"], owner="learner")
        with raw_session(d, "learner") as s:
            create = P.Frame("", 0, 0, {"kind": "create", "world": "elsewhere", "scenario": "online_continuous"})
            assert refused(s, P.namespace_ctl("other"), create)
        with Client(d.endpoint, "other", zenoh_config=d.files["admin"], owner=False) as admin:
            assert admin.worlds() == [], "the daemon saw the learner's request in another namespace"
        for role in ("worker-w0-0", "monitor"):
            # Neither may reach a control key: the hello already fails, at once, naming ACL.
            t = time.monotonic()
            with pytest.raises(DaemonUnavailable, match="access control"):
                Client(d.endpoint, connect_timeout=3.0, zenoh_config=d.files[role], owner=False)
            assert time.monotonic() - t < 3.0
            with raw_session(d, role) as s:
                create = P.Frame("", 0, 0, {"kind": "create", "world": f"by-{role}", "scenario": "online_continuous"})
                assert refused(s, P.namespace_ctl("default"), create)
                assert refused(s, P.world_ctl("default", "w0"), P.Frame("w0", 0, 0, {"kind": "close"}))
        assert learner.worlds() == ["w0"], "nothing the worker or the monitor sent was done"

        # The worker of obstacle 0: its own observations arrive, obstacle 1's do not; its
        # actions for obstacle 0 count, its actions for obstacle 1 never reach the daemon.
        got: dict[int, list[bytes]] = {0: [], 1: []}
        with raw_session(d, "worker-w0-0") as w, raw_session(d, "monitor") as m:
            seen = {0: 0, 1: 0}
            pubs = {j: w.declare_publisher(P.action_key("default", "w0", j), congestion_control=zenoh.CongestionControl.BLOCK) for j in (0, 1)}

            def answer(j: int):
                def on(sample) -> None:
                    got[j].append(sample.payload.to_bytes())
                    f = P.decode(got[j][-1])
                    for k in (0, 1):  # answers for both obstacles, as a rogue worker would
                        pubs[k].put(P.encode(P.Frame("w0", f.episode, f.step, {"kind": "action", "obstacle": k}, {"action": np.zeros(2, np.float32)})))
                        seen[k] += 1

                return on

            subs = [w.declare_subscriber(P.observation_key("default", "w0", j), answer(j)) for j in (0, 1)]
            states: list[bytes] = []
            mon = [m.declare_subscriber(P.state_key("default", "w0"), lambda s: states.append(s.payload.to_bytes()))]
            episodes: list[dict] = []
            mon.append(m.declare_subscriber("envopt/default/w0/episode", lambda s: episodes.append(P.decode(s.payload.to_bytes()).body["summary"])))
            # The monitor may not act either.
            m.put(P.action_key("default", "w0", 1), P.encode(P.Frame("w0", 1, 0, {"kind": "action", "obstacle": 1}, {"action": np.zeros(2, np.float32)})))
            time.sleep(0.5)  # the declarations reach the router
            learner.reset("w0", 1)
            summary = wait_for(lambda: episodes[-1] if episodes else None, 60.0, "the episode summary")
            for s in subs + mon + list(pubs.values()):
                s.undeclare()
    assert got[0] and not got[1], {j: len(v) for j, v in got.items()}
    assert states, "the monitor receives the world's states"
    steps = summary["steps"]
    # Obstacle 0 answered every step itself; obstacle 1's answers were dropped by the router,
    # so the daemon defaulted it at every deadline.
    assert summary["defaulted"] == [0, steps], summary
    log = stopped_log(d)
    assert counter(log, "actions") == seen[0], (seen, log[-1500:])


def test_a_worker_sends_round_messages_as_itself_and_hears_only_its_inbox(acl_daemon):
    """K > 1: worker 0 may put its round message for worker 1 (``…/msg/1/0/l``) but not one
    that names obstacle 2 as its sender; worker 1 hears its inbox, and its subscription to worker
    0's inbox is refused."""
    d = acl_daemon
    got: dict[str, list[str]] = {"inbox": [], "other": []}
    with raw_session(d, "worker-w0-0") as w0, raw_session(d, "worker-w0-1") as w1:
        subs = [
            w1.declare_subscriber(P.inbox_key("default", "w0", 1), lambda s: got["inbox"].append(str(s.key_expr))),
            w1.declare_subscriber(P.inbox_key("default", "w0", 0), lambda s: got["other"].append(str(s.key_expr))),
        ]
        time.sleep(0.5)  # the declarations reach the router
        for sender, to in ((2, 1), (0, 0), (0, 1)):  # forged, for another inbox, allowed
            w0.put(P.message_key("default", "w0", to, sender, 1), b"round message")
        wait_for(lambda: got["inbox"] or None, 10.0, "worker 0's message in worker 1's inbox")
        time.sleep(0.5)  # anything refused would have come by now
        for sub in subs:
            sub.undeclare()
    assert got == {"inbox": [P.message_key("default", "w0", 1, 0, 1)], "other": []}, got


# -- owners bound to certificates -----------------------------------------------------------


@pytest.fixture
def owners_daemon(pki, tmp_path):
    """Mutual TLS, the ACL of learners alice and bob (and the test's admin), ``--bind-owners``
    and a 1 s lease grace."""
    ep = tls_endpoint()
    acl = access_control("default", learners=["alice", "bob"])
    with_admin(acl)
    conf = daemon_config(acl, [ep], str(pki.ca.cert), str(pki.daemon.cert), str(pki.daemon.key))
    files = {cn: client_file(pki, cn) for cn in ("alice", "bob", "admin")}
    d = tls_daemon(write(tmp_path / "owners.json5", conf), ep, tmp_path / "daemon.log", files["admin"], "--bind-owners", "--lease-grace-ms", "1000")
    d.files = files
    yield d
    d.stop()


def test_an_owner_is_its_certificate_and_no_other_learner_can_act_for_it(owners_daemon):
    """Issue 28's probes, under mutual TLS: bob cannot create worlds as alice (on her key the ACL
    refuses; on the namespace key the daemon refuses, naming --bind-owners), and his token for
    alice is refused by the ACL, so alice's worlds close one grace period after she leaves."""
    d = owners_daemon
    with Client(d.endpoint, zenoh_config=d.files["admin"], owner=False) as admin:
        alice = Client(d.endpoint, zenoh_config=d.files["alice"], owner="alice")
        alice.create("a0", "online_continuous", SHORT)
        with raw_session(d, "bob") as bob:
            create = P.Frame("", 0, 0, {"kind": "create", "world": "forged", "scenario": "online_continuous", "owner": "alice"})
            assert refused(bob, P.owner_ctl("default", "alice"), create), "the ACL lets bob query alice's key"
            replies = list(bob.get(P.namespace_ctl("default"), payload=P.encode(create), timeout=3.0))
            (reply,) = [P.decode(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
            assert reply.body["code"] == "invalid_request" and "--bind-owners" in reply.body["message"], reply.body
            token = bob.liveliness().declare_token(P.owner_token("default", "alice", "bob-session"))
            # Bob's own owner works as usual.
            with Client(d.endpoint, zenoh_config=d.files["bob"], owner="bob") as b:
                b.create("b0", "online_continuous", SHORT)
            assert admin.worlds() == ["a0", "b0"]
            alice.close()
            left = time.monotonic()
            wait_for(lambda: "a0" not in admin.worlds(), 10.0, "alice's world closed although bob declared her token")
            assert time.monotonic() - left >= 0.9
            token.undeclare()
    assert "forged" not in "".join(admin_worlds_after(d))


def admin_worlds_after(d) -> list[str]:
    with Client(d.endpoint, zenoh_config=d.files["admin"], owner=False) as admin:
        return admin.worlds()
