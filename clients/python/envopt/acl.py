"""zenoh access control for an envopt deployment: three roles, each a certificate common name.

The daemon is the zenoh router its clients connect to, so its ACL (zenoh's own
``access_control``: rules, subjects, policies) decides what reaches it. Everything is denied
unless a role's rule allows it. The rules are on ingress, from the client towards the daemon:
what a client may send and declare. On egress every subject may receive what it has
subscribed to or asked for in the namespace.

- **learner**: queries on ``envopt/<ns>/ctl`` and ``envopt/<ns>/<world>/ctl``, so it can create,
  step, reset, list and close worlds; subscriptions to ``state``, ``episode`` and ``events``;
  liveliness queries in the namespace (the daemon's token, the workers' tokens). Its owner is
  its common name: it may query ``envopt/<ns>/owner/<CN>/ctl`` and declare the owner tokens
  ``envopt/<ns>/owner/<CN>/*``, no other owner's. With ``envopt serve --bind-owners`` (a create
  naming an owner is taken on that owner's key only) no learner can create worlds as another,
  use up another's quota, or keep another's worlds alive. Learners then use
  ``Client(owner=<CN>)``.
- **worker** for obstacle ``j`` of world ``w``: subscribes to its own ``w/obs/j`` and
  publishes on its own ``w/act/j``. With K > 1 it also puts its messages to its listeners i on
  ``w/msg/*/j/*`` (receiver, sender j, round: it cannot speak for another sender) and subscribes
  to its own inbox ``w/msg/j/*/*`` only. It holds its token ``w/worker/j`` and watches
  the daemon's. It may send no query, so it cannot reach a control key.
- **monitor**: subscribes to ``state``, ``episode`` and ``events`` only (and watches the
  daemon's token).

A refused put or declaration is dropped by the router. The daemon never sees it, and zenoh
tells the sender nothing. A refused query completes without a reply, which :class:`Client`
reports as :class:`DaemonUnavailable` naming access control as one cause. Subjects are
matched by the common name of the certificate a client presents under mutual TLS
(``transport/link/tls/enable_mtls``). Without TLS there are no common names, and the ACL can
only go by interface.

``python -m envopt.acl --namespace NS --learner CN --worker WORLD:J:CN --monitor CN
[--tls-ca …] > daemon.json5`` writes a daemon configuration for ``envopt serve
--zenoh-config``. ``docker/acl.example.json5`` is its output for one learner, three workers
and a monitor.
"""

import argparse
import json
import sys
from collections.abc import Iterable, Sequence

from . import connection
from . import protocol as P

_ALL = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


def _rule(rid: str, messages: list[str], keys: list[str], flows: Iterable[str] = ("ingress",)) -> dict:
    return {"id": rid, "permission": "allow", "flows": list(flows), "messages": messages, "key_exprs": keys}


def access_control(namespace: str, learners: Sequence[str] = (), workers: Sequence[tuple[str, int, str]] = (), monitors: Sequence[str] = ()) -> dict:
    """zenoh's ``access_control`` section for ``namespace``: ``learners`` and ``monitors`` are
    certificate common names; ``workers`` are ``(world, obstacle, common name)``."""
    ns = f"envopt/{namespace}"
    streams = [f"{ns}/*/state", f"{ns}/*/episode", f"{ns}/*/events"]
    rules = [
        _rule("receive", _ALL, [f"{ns}/**"], flows=["egress"]),
        _rule("see-daemon", ["liveliness_query", "declare_liveliness_subscriber"], [f"{ns}/daemon"]),
        _rule("learner", ["query"], [f"{ns}/ctl", f"{ns}/*/ctl"]),
        _rule("learner-watch", ["liveliness_query", "declare_liveliness_subscriber"], [f"{ns}/**"]),
        _rule("streams", ["declare_subscriber"], streams),
    ]
    subjects, policies = [], []

    def subject(sid: str, cns: Sequence[str], rule_ids: list[str]) -> None:
        subjects.append({"id": sid, "cert_common_names": list(cns)})
        policies.append({"id": f"{sid}-policy", "rules": ["receive", "see-daemon", *rule_ids], "subjects": [sid]})

    if learners:
        subject("learners", learners, ["learner", "learner-watch", "streams"])
    for cn in learners:
        # Each learner acts as its own owner only (its common name is the owner id).
        if (error := P.id_error("owner", cn)) is not None:
            raise ValueError(f"learner common name: {error}")
        rid = f"owner-{cn}"
        rules.append(_rule(f"{rid}-ctl", ["query"], [f"{ns}/owner/{cn}/ctl"]))
        rules.append(_rule(f"{rid}-tokens", ["liveliness_token"], [f"{ns}/owner/{cn}/*"]))
        subjects.append({"id": rid, "cert_common_names": [cn]})
        policies.append({"id": f"{rid}-policy", "rules": [f"{rid}-ctl", f"{rid}-tokens"], "subjects": [rid]})
    if monitors:
        subject("monitors", monitors, ["streams"])
    for world, j, cn in workers:
        w = f"{ns}/{world}"
        rid = f"worker-{world}-{j}"
        rules.append(_rule(f"{rid}-sub", ["declare_subscriber"], [f"{w}/obs/{j}", f"{w}/msg/{j}/*/*"]))
        rules.append(_rule(f"{rid}-pub", ["put"], [f"{w}/act/{j}", f"{w}/msg/*/{j}/*"]))
        rules.append(_rule(f"{rid}-token", ["liveliness_token"], [f"{w}/worker/{j}"]))
        subject(rid, [cn], [f"{rid}-sub", f"{rid}-pub", f"{rid}-token"])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def daemon_config(acl: dict, listen: Sequence[str] = (), ca: str | None = None, cert: str | None = None, key: str | None = None) -> dict:
    """A whole daemon configuration: the ACL, the listen endpoints and mutual TLS (when the
    CA, the daemon's certificate and its key are given)."""
    conf: dict = {"access_control": acl}
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    if ca or cert or key:
        if not (ca and cert and key):
            raise ValueError("TLS needs the CA, the daemon's certificate and its key together (--tls-ca, --tls-cert, --tls-key)")
        conf["transport"] = {"link": {"tls": {"root_ca_certificate": ca, "listen_certificate": cert, "listen_private_key": key, "enable_mtls": True}}}
    return conf


def client_config(ca: str, cert: str, key: str) -> dict:
    """A client's configuration for mutual TLS (for ``Client(zenoh_config=…)``, the worker's
    ``--zenoh-config`` or ``ENVOPT_ZENOH_CONFIG``): the CA that signed the daemon's
    certificate, and this client's certificate and key."""
    return {"transport": {"link": {"tls": {"root_ca_certificate": ca, "connect_certificate": cert, "connect_private_key": key, "enable_mtls": True}}}}


def _worker(text: str) -> tuple[str, int, str]:
    world, j, cn = text.split(":", 2) if text.count(":") >= 2 else (None, None, None)
    if world is None or j is None or not j.isdigit() or not cn:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WORLD:OBSTACLE:COMMON_NAME, e.g. w0:3:worker-w0-3")
    return world, int(j), cn


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.acl", description="Print a daemon zenoh configuration with access control for three roles.")
    connection.add_arguments(p, endpoint=False)
    p.add_argument("--learner", action="append", default=[], metavar="CN", help="a learner's certificate common name (repeatable)")
    p.add_argument("--worker", action="append", default=[], type=_worker, metavar="WORLD:J:CN", help="the worker of obstacle J of WORLD (repeatable)")
    p.add_argument("--monitor", action="append", default=[], metavar="CN", help="a monitor's certificate common name (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tls/0.0.0.0:7447 (repeatable)")
    p.add_argument("--tls-ca", help="the CA that signs every client's certificate")
    p.add_argument("--tls-cert", help="the daemon's certificate")
    p.add_argument("--tls-key", help="the daemon's private key")
    a = p.parse_args(argv)
    try:
        conf = daemon_config(access_control(a.namespace, a.learner, a.worker, a.monitor), a.listen, a.tls_ca, a.tls_cert, a.tls_key)
    except ValueError as e:
        p.error(str(e))
    json.dump(conf, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
