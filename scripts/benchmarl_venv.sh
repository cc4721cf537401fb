#!/usr/bin/env bash
# BenchMARL's virtualenv (target/benchmarl-venv by default). The newest BenchMARL on PyPI (1.5.2)
# wants torchrl>=0.10,<0.12 and the main venv pins torchrl 0.15.0, so envopt's TorchRL envs are
# tested at both ends of the supported range: 0.15 in .venv, 0.11 here. The venv holds envopt's
# dependencies with the `benchmarl` and `test` extras of clients/python/pyproject.toml (the pins
# live there), installed by scripts/dev_venv.py, which also puts the checkout on the path.
# PyPI has no CPU-only torch for Linux x86_64: torch 2.10.0 brings its CUDA libraries (about
# 7 GB, about 5 minutes to build). Idempotent: a stamp holds a hash of pyproject.toml and of this
# script, and a second run with the same ones does nothing.
#
#     scripts/benchmarl_venv.sh            # or BENCHMARL_VENV=DIR scripts/benchmarl_venv.sh
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${BENCHMARL_VENV:-target/benchmarl-venv}
PYTHON=${PYTHON:-python3}
STAMP=$VENV/.envopt-benchmarl
KEY=$(cat clients/python/pyproject.toml scripts/benchmarl_venv.sh scripts/dev_venv.py | sha256sum | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$KEY" ]; then
    echo "benchmarl_venv: $VENV is up to date"
    exit 0
fi

echo "benchmarl_venv: building $VENV"
rm -rf "$VENV"
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install --quiet --disable-pip-version-check --upgrade pip
"$VENV/bin/python" scripts/dev_venv.py clients/python benchmarl,test
"$VENV/bin/python" -c 'import benchmarl, torchrl, tensordict, torch, envopt; print("benchmarl_venv: torchrl", torchrl.__version__, "tensordict", tensordict.__version__, "torch", torch.__version__)'
echo "$KEY" >"$STAMP"
