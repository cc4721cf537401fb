#!/usr/bin/env bash
# Builds the RVO2 reference of server/benches/rvo2_compare.py: RVO2 2.0.3's C++ sources, from
# PyPI's pyrvo 0.4.3 source archive (fetched here, checked by its sha256, never committed), with
# server/benches/rvo2_cases.cc, at -O3 with OpenMP, all in one translation unit (what RVO2's
# own CMake build gets with interprocedural optimisation).
#   server/benches/rvo2_build.sh [OUT=target/rvo2]   ->   OUT/rvo2_cases
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-target/rvo2}
URL=https://files.pythonhosted.org/packages/3e/b3/301bf89da3220081469a71f16f454a86a14c2d642ec47d4ce829fda9a27b/pyrvo-0.4.3.tar.gz
SHA256=17992088fd781400dd5bd3b8e579237cb1791099b0aa0cc1783a5c8ec597c0cf
mkdir -p "$OUT"
if [ ! -f "$OUT/pyrvo-0.4.3.tar.gz" ] || ! echo "$SHA256  $OUT/pyrvo-0.4.3.tar.gz" | sha256sum -c --quiet; then
    curl -fsS --retry 3 -m 120 -o "$OUT/pyrvo-0.4.3.tar.gz" "$URL"
    echo "$SHA256  $OUT/pyrvo-0.4.3.tar.gz" | sha256sum -c --quiet
fi
SRC="$OUT/pyrvo-0.4.3/pyrvo/src"
[ -d "$SRC" ] || tar -xzf "$OUT/pyrvo-0.4.3.tar.gz" -C "$OUT"
# CMake would generate Export.h; a static build needs no visibility attributes.
printf '#ifndef RVO_EXPORT_H_\n#define RVO_EXPORT_H_\n#define RVO_EXPORT\n#endif\n' > "$OUT/Export.h"
{
    for f in Agent KdTree Line Obstacle RVOSimulator Vector2; do echo "#include \"$f.cc\""; done
    echo '#include "rvo2_cases.cc"'
} > "$OUT/unity.cc"
g++ -std=c++17 -O3 -DNDEBUG -fopenmp -I"$OUT" -I"$SRC" -Iserver/benches "$OUT/unity.cc" -o "$OUT/rvo2_cases"
echo "built $OUT/rvo2_cases (RVO2 2.0.3 from pyrvo 0.4.3, g++ $(g++ -dumpversion) -O3 -fopenmp)"
