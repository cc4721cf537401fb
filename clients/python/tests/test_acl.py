"""``envopt.acl``: the shipped example is its output, zenoh accepts what it writes, and bad
arguments are refused with the reason (the rules themselves are tested against a real daemon
in tests/security/test_tls_acl.py)."""

import contextlib
import io
import json
import pathlib

import pytest
import zenoh

from envopt.acl import main

EXAMPLE = pathlib.Path(__file__).resolve().parents[3] / "docker" / "acl.example.json5"
ARGS = ["--namespace", "default", "--learner", "learner", "--monitor", "monitor", "--listen", "tls/0.0.0.0:7447"]
ARGS += [a for j in range(3) for a in ("--worker", f"fleet:{j}:worker-fleet-{j}")]
ARGS += ["--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/daemon.pem", "--tls-key", "/certs/daemon-key.pem"]


def run(argv) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return out.getvalue()


def test_the_shipped_example_is_the_generators_output_and_zenoh_reads_it(tmp_path):
    text = run(ARGS)
    assert json.loads(text) == json.loads(EXAMPLE.read_text()), "docker/acl.example.json5 is stale: regenerate it with python -m envopt.acl (see its header)"
    conf = zenoh.Config.from_file(str(EXAMPLE))
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--worker", "w0:x:cn"], "WORLD:OBSTACLE:COMMON_NAME"),
        (["--worker", "w0"], "WORLD:OBSTACLE:COMMON_NAME"),
        (["--tls-ca", "ca.pem"], "TLS needs the CA"),
    ],
)
def test_bad_arguments_are_refused_with_the_reason(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and needle in capsys.readouterr().err
