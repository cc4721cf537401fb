"""Pinned CPU kernels (``envopt.cpu``): the pinned environment, the refused mode, and two
trainings on two emulated CPUs giving one checkpoint, bit for bit, where the machine's own
kernels give two."""

import json
import os
import subprocess
import sys

import pytest

from envopt import cpu

torch = pytest.importorskip("torch")

# A CPU of x86-64-v2 only (no AVX2, no FMA), as far as the libraries can be told so on this
# machine: ATen's baseline kernels, MKL up to SSE4.2, numpy's baseline loops, OpenBLAS's
# Nehalem kernels, glibc's libm without its FMA variants.
OLD_CPU = {
    "ATEN_CPU_CAPABILITY": "default",
    "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "NEHALEM",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX,-AVX2,-FMA,-FMA4",
}
SETTINGS = {"this_cpu": {}, "old_cpu": OLD_CPU}


def test_the_pinned_environment_holds_every_setting_and_keeps_other_tunables():
    env = cpu.pinned_environ({"PATH": "/bin", "GLIBC_TUNABLES": "glibc.malloc.arena_max=2:glibc.cpu.hwcaps=-AVX"})
    assert cpu.is_pinned(env) and env["PATH"] == "/bin" and env[cpu.MODE] == "pinned"
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2:glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4"
    assert cpu.pinned_environ(env) == env
    for key in cpu.PINNED:
        assert not cpu.is_pinned({k: v for k, v in env.items() if k != key}), key
    assert not cpu.is_pinned({**env, "ATEN_CPU_CAPABILITY": "avx2"})


@pytest.mark.parametrize("value,expected", [("", "pinned"), ("pinned", "pinned"), ("Native", "native")])
def test_the_mode_comes_from_envopt_cpu(value, expected):
    assert cpu.mode({cpu.MODE: value}) == expected
    assert cpu.mode({}) == "pinned"


def test_a_bad_mode_is_refused_with_the_variable_named():
    with pytest.raises(cpu.CpuModeError, match="ENVOPT_CPU='fast'"):
        cpu.mode({cpu.MODE: "fast"})
    r = subprocess.run([sys.executable, "-m", "envopt.train", "--help"], env={**os.environ, cpu.MODE: "fast"}, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "python -m envopt.train: ENVOPT_CPU='fast'" in r.stderr, r.stderr


def _clean_environ():
    """This process's environment without any CPU pinning of its own or of an older scheme."""
    return {k: v for k, v in os.environ.items() if k not in cpu.PINNED and k not in OLD_CPU and k != cpu.MODE}


def test_a_command_starts_again_pinned_and_records_its_kernels():
    code = "import sys, json; from envopt import cpu; cpu.reexec_pinned('t'); import numpy, torch; print(json.dumps(cpu.status()))"
    r = subprocess.run([sys.executable, "-c", code], env=_clean_environ(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    status = json.loads(r.stdout)
    assert status["mode"] == "pinned" and status["torch_capability"] == "DEFAULT", status
    assert not any(f in status["numpy_dispatch"] for f in ("X86_V3", "X86_V4")), status


def _run(argv, env):
    r = subprocess.run([sys.executable, "-m", *argv], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def _same(a, b):
    """Whether two checkpoints hold the same weights and optimizer state, bit for bit."""
    for part in ("policy", "critic"):
        if a[part].keys() != b[part].keys() or not all(torch.equal(a[part][k], b[part][k]) for k in a[part]):
            return False
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    return all(torch.equal(sa[i][k], sb[i][k]) for i in sa for k in sa[i])


needs_vector_kernels = pytest.mark.skipif(
    torch.backends.cpu.get_cpu_capability() == "DEFAULT", reason="this CPU has no vector kernels beyond the baseline to tell apart"
)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Four short trainings: pinned and native, each on this CPU and on the emulated old one,
    against one daemon; the checkpoints by (mode, cpu)."""
    from conftest import start_daemon

    daemon = start_daemon()
    tmp = tmp_path_factory.mktemp("cpu")
    args = ["--worlds", "2", "--steps-per-batch", "16", "--frames", "96", "--minibatch", "16", "--hidden", "16", "--epochs", "2", "--threads", "1"]
    out = {}
    try:
        for mode in ("pinned", "native"):
            for name, settings in SETTINGS.items():
                folder = tmp / f"{mode}-{name}"
                env = {**_clean_environ(), **settings, cpu.MODE: mode}
                _run(["envopt.train", *args, "--out", str(folder), "--endpoint", daemon.endpoint, "--no-progress"], env)
                out[mode, name] = torch.load(folder / "checkpoint.pt", weights_only=False)
                out[mode, name]["path"] = folder / "checkpoint.pt"
        yield daemon, tmp, out
    finally:
        daemon.stop()


@needs_vector_kernels
def test_two_emulated_cpus_train_the_same_checkpoint_when_pinned_and_two_when_native(runs):
    _, _, runs = runs
    for name in SETTINGS:
        assert runs["pinned", name]["cpu"]["mode"] == "pinned" and runs["pinned", name]["cpu"]["torch_capability"] == "DEFAULT"
        assert runs["native", name]["cpu"]["mode"] == "native"
    assert runs["native", "this_cpu"]["cpu"]["torch_capability"] != "DEFAULT"
    # The control: without the pin, the two settings train two policies (else this test could not fail).
    assert not _same(runs["native", "this_cpu"], runs["native", "old_cpu"])
    assert _same(runs["pinned", "this_cpu"], runs["pinned", "old_cpu"])
    assert runs["pinned", "this_cpu"]["sim_steps"] == runs["pinned", "old_cpu"]["sim_steps"]


_FORWARD = """
import hashlib, sys
from envopt import cpu
cpu.reexec_pinned("forward")
import numpy as np
from envopt.policy import PolicyFile
policy = PolicyFile.from_checkpoint(sys.argv[1])
rows = np.random.default_rng(7).uniform(-1, 1, (64, 10, policy.width))
print(cpu.status()["mode"], hashlib.sha256(policy.act(rows).tobytes() + np.exp(8 * rows).tobytes()).hexdigest())
"""


@needs_vector_kernels
def test_two_emulated_cpus_give_the_same_float64_forward_of_an_exported_policy_when_pinned_and_not_when_native(runs):
    """The numpy half: the exported policy's float64 forward (OpenBLAS's GEMM, numpy's
    ``tanh``), as ``envopt.evaluate`` and the workers run it, before the float32 of the wire
    rounds most of a difference away; and libm, through numpy's float64 ``exp``."""
    _, _, runs = runs
    digests = {}
    for mode in ("pinned", "native"):
        for name, settings in SETTINGS.items():
            env = {**_clean_environ(), **settings, cpu.MODE: mode}
            r = subprocess.run([sys.executable, "-c", _FORWARD, str(runs["pinned", "this_cpu"]["path"])], env=env, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stderr[-2000:]
            got_mode, digests[mode, name] = r.stdout.split()
            assert got_mode == mode
    assert digests["native", "this_cpu"] != digests["native", "old_cpu"]
    assert digests["pinned", "this_cpu"] == digests["pinned", "old_cpu"]


def test_the_cpu_command_runs_a_command_pinned_or_as_it_is():
    def run(*argv, **env):
        environ = {**_clean_environ(), **env}
        return subprocess.run([sys.executable, "-m", "envopt.cpu", *argv], env=environ, capture_output=True, text=True, timeout=60)

    r = run("sh", "-c", "echo $ATEN_CPU_CAPABILITY $ENVOPT_CPU")
    assert (r.returncode, r.stdout.split()) == (0, ["default", "pinned"]), r.stderr
    exports = run().stdout
    assert "export ATEN_CPU_CAPABILITY=default" in exports and "export GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4" in exports
    r = run("sh", "-c", "echo ${ATEN_CPU_CAPABILITY:-unset}", ENVOPT_CPU="native")
    assert (r.returncode, r.stdout.strip()) == (0, "unset")
    assert run(ENVOPT_CPU="native").stdout == ""
    r = run("true", ENVOPT_CPU="fast")
    assert r.returncode == 2 and "ENVOPT_CPU='fast'" in r.stderr
    r = run("no-such-command-here")
    assert r.returncode == 127 and "cannot run 'no-such-command-here'" in r.stderr
