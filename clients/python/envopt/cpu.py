"""Pinned CPU kernels: the same bits from training and evaluation on any x86-64 CPU.

torch, numpy and the C library pick their kernels by the CPU they run on: ATen's AVX2 or
AVX-512 loops, MKL's and OpenBLAS's GEMM kernels, numpy's dispatched ufunc loops, glibc's FMA
variants of ``exp``, ``log``, ``sin`` and ``cos``. Each sums and rounds in its own order; PPO
amplifies a last-bit difference, and another machine trains another policy. Pinned, every one
of them takes a path that every CPU numpy 2 runs on (x86-64-v2) has, whatever the CPU:

- ``ATEN_CPU_CAPABILITY=default``: torch's ATen kernels of the baseline build, not the AVX2 or
  AVX-512 ones (elementwise ops, reductions, the random normal fill);
- ``MKL_CBWR=COMPATIBLE,STRICT``: MKL's conditional numerical reproducibility (torch's BLAS):
  the same GEMM path on every x86 CPU, whatever the alignment of the operands;
- ``ONEDNN_MAX_CPU_ISA=SSE41``, and oneDNN and NNPACK switched off in torch (:func:`pin_torch`):
  their convolutions choose their blocking by ISA and cache size, so the offline designer's
  convolutions go through ATen's im2col and MKL's GEMM instead;
- ``NPY_DISABLE_CPU_FEATURES``: numpy's loops of its baseline (x86-64-v2), not the AVX2 and
  AVX-512 ones (the exported policies' numpy forward: ``tanh``, ``exp``, sums);
- ``OPENBLAS_CORETYPE=NEHALEM``: numpy's OpenBLAS kernels for x86-64-v2;
- ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4``: glibc's libm without its FMA variants
  (read by the dynamic loader, so it takes effect in a new process only).

``python -m envopt.train``, ``envopt.evaluate`` and ``envopt.energy`` start again in a new
process with these settings (:func:`reexec_pinned`) before they import numpy's or torch's
kernels, and they record the kernels in force with their results (:func:`status`).
``ENVOPT_CPU=native`` keeps the machine's own kernels (faster, reproducible on this CPU only).

What this pins is the CPU's part. The same bits also need the same software: the pinned
versions of torch, numpy and zenoh (``pyproject.toml``), the same glibc (a Debian 12 one here,
or the docker image), the same daemon binary, and the same number of torch threads (a
setting of the run).
"""

import os
import sys
from collections.abc import Mapping, MutableMapping, Sequence
from typing import Any

MODE = "ENVOPT_CPU"
PINNED_MODE, NATIVE_MODE = "pinned", "native"
_HWCAPS = "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4"

# Read by each library when it starts (numpy, OpenBLAS, MKL, glibc's loader) or when torch
# dispatches its first kernel.
PINNED: Mapping[str, str] = {
    "ATEN_CPU_CAPABILITY": "default",
    "MKL_CBWR": "COMPATIBLE,STRICT",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "NEHALEM",
}


class CpuModeError(ValueError):
    """``ENVOPT_CPU`` holds something other than ``pinned`` or ``native``."""


def mode(environ: Mapping[str, str] = os.environ) -> str:
    """``pinned`` (the default) or ``native``, from ``ENVOPT_CPU``."""
    value = environ.get(MODE, PINNED_MODE).strip().lower() or PINNED_MODE
    if value not in (PINNED_MODE, NATIVE_MODE):
        raise CpuModeError(f"{MODE}={environ[MODE]!r}: expected {PINNED_MODE!r} (the default) or {NATIVE_MODE!r}")
    return value


def pinned_environ(environ: Mapping[str, str]) -> dict[str, str]:
    """``environ`` with the pinned kernels' variables; other glibc tunables are kept."""
    env = dict(environ)
    env.update(PINNED)
    tunables = [t for t in env.get("GLIBC_TUNABLES", "").split(":") if t and not t.startswith("glibc.cpu.hwcaps=")]
    env["GLIBC_TUNABLES"] = ":".join([*tunables, _HWCAPS])
    env[MODE] = PINNED_MODE
    return env


def is_pinned(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether ``environ`` holds every pinned setting (as a process started by
    :func:`reexec_pinned` does)."""
    return all(environ.get(k) == v for k, v in PINNED.items()) and _HWCAPS in environ.get("GLIBC_TUNABLES", "").split(":")


def reexec_pinned(prog: str, argv: Sequence[str] | None = None, environ: MutableMapping[str, str] = os.environ) -> None:
    """Replaces this process by the same command with the pinned kernels, unless they are
    already in force or ``ENVOPT_CPU=native``. Call it first in a command's ``__main__``: the
    loader, numpy and MKL read their settings once, when the process starts. A bad
    ``ENVOPT_CPU`` ends the command (exit status 2) with ``prog`` and the value named."""
    try:
        if mode(environ) == NATIVE_MODE or is_pinned(environ):
            return
    except CpuModeError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    argv = list(sys.orig_argv if argv is None else argv)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *argv[1:]], pinned_environ(environ))


def pin_torch() -> None:
    """In a pinned process, switches off torch's oneDNN and NNPACK convolutions (ATen's im2col
    and MKL's GEMM take them) and asks for torch's deterministic algorithms."""
    if not is_pinned():
        return
    import torch

    torch.backends.mkldnn.enabled = False
    torch.backends.nnpack.set_flags(False)
    torch.use_deterministic_algorithms(True)


def status() -> dict[str, Any]:
    """The kernels in force, for a run's records: the mode, and what torch (when imported) and
    numpy say they use."""
    out: dict[str, Any] = {"mode": PINNED_MODE if is_pinned() else NATIVE_MODE}
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch_capability"] = torch.backends.cpu.get_cpu_capability()
        out["torch_mkldnn"] = bool(torch.backends.mkldnn.enabled)
    np = sys.modules.get("numpy")
    if np is not None:
        try:
            from numpy._core._multiarray_umath import __cpu_features__  # noqa: PLC0415 (private: numpy has no public list of the loops in use)

            out["numpy_dispatch"] = sorted(k for k, v in __cpu_features__.items() if v and k.startswith("X86_V"))
        except ImportError:
            pass
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m envopt.cpu [--] COMMAND [ARG ...]`` runs COMMAND with the pinned kernels (the
    daemon, say, so that its libm is pinned too); without a command, prints the settings as
    shell ``export`` lines. Under ``ENVOPT_CPU=native`` it runs COMMAND as it is and prints
    nothing."""
    import shlex

    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["--"]:
        args = args[1:]
    if args[:1] in (["-h"], ["--help"]):
        print((main.__doc__ or "").replace("\n    ", "\n"))
        return 0
    try:
        native = mode() == NATIVE_MODE
    except CpuModeError as e:
        print(f"python -m envopt.cpu: {e}", file=sys.stderr)
        return 2
    env = dict(os.environ) if native else pinned_environ(os.environ)
    if not args:
        for key in [] if native else [*PINNED, "GLIBC_TUNABLES", MODE]:
            print(f"export {key}={shlex.quote(env[key])}")
        return 0
    try:
        os.execvpe(args[0], args, env)
    except OSError as e:
        print(f"python -m envopt.cpu: cannot run {args[0]!r}: {e.strerror}", file=sys.stderr)
        return 127


if __name__ == "__main__":
    raise SystemExit(main())
