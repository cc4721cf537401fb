#!/usr/bin/env bash
# BenchMARL for `make test`: the `benchmarl` extra of clients/python/pyproject.toml (BenchMARL
# 1.5.2, torchrl 0.11.1, tensordict 0.11.0, hydra, av, torchvision), installed without
# dependencies into target/benchmarl-overlay, to be put before .venv's packages on the path
# (PYTHONPATH). It is .venv's torch 2.15.0 underneath, which torchrl 0.11.1 allows: a second venv
# with its own torch would cost 7.3 GB of disk and about 5 minutes, and a CI machine short of
# disk failed there. With the overlay the tests see torchrl 0.11.1 and BenchMARL; without it,
# torchrl 0.15.0: the two ends of envopt.torchrl's range. Redone only when the extra changes
# (scripts/overlay.sh).
#
#     scripts/benchmarl_overlay.sh [DIR] [PYTHON]     # defaults: target/benchmarl-overlay .venv/bin/python
set -euo pipefail
cd "$(dirname "$0")/.."
exec scripts/overlay.sh benchmarl "${1:-target/benchmarl-overlay}" "${2:-.venv/bin/python}" \
    'import benchmarl, torchrl, tensordict, torch; from benchmarl.experiment import Experiment; print("benchmarl_overlay: torchrl", torchrl.__version__, "tensordict", tensordict.__version__, "torch", torch.__version__)' \
    torch==
