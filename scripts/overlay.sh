#!/usr/bin/env bash
# An extra of clients/python/pyproject.toml whose pins cannot live in .venv beside the others
# (BenchMARL's torchrl 0.11, RLlib's gymnasium 1.2), installed without dependencies into a
# folder of its own, to be put before .venv's packages on the path (PYTHONPATH). The pins that
# .venv already holds (given by prefix, e.g. torch== or ray==) are left out: the overlay runs on
# .venv's copies. Redone only when the extra changes (a stamp holds its hash); CHECK is Python
# run with the overlay on the path once it is installed (an import that must work).
#
#     scripts/overlay.sh EXTRA DIR PYTHON CHECK [PREFIX ...]
set -euo pipefail
cd "$(dirname "$0")/.."

EXTRA=$1 DIR=$2 PY=$3 CHECK=$4
shift 4
mapfile -t PINS < <("$PY" -c '
import sys, tomllib
pins = tomllib.load(open(sys.argv[1], "rb"))["project"]["optional-dependencies"][sys.argv[2]]
print(*(r for r in pins if not r.startswith(tuple(sys.argv[3:]))), sep="\n")' clients/python/pyproject.toml "$EXTRA" "$@")
STAMP=$DIR/.envopt-$EXTRA
KEY=$(printf '%s\n' "${PINS[@]}" | sha256sum | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$KEY" ]; then
    echo "${EXTRA}_overlay: $DIR is up to date"
    exit 0
fi
echo "${EXTRA}_overlay: installing ${PINS[*]} into $DIR"
rm -rf "$DIR"
"$PY" -m pip install --quiet --disable-pip-version-check --no-deps --target "$DIR" "${PINS[@]}"
PYTHONPATH=$DIR "$PY" -W ignore -c "$CHECK"
echo "$KEY" >"$STAMP"
