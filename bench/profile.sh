#!/bin/sh
# Where Firn's time goes, on the benchmark scene (bench/neohookean_cube.toml), 1 MPI rank.
#   1. PETSc -log_view at 64^3 cells, 30 steps: the per-event table (FirnP2G, FirnG2P, ...).
#   2. callgrind at 32^3 cells, 10 steps: instruction counts per function (repeatable), and
#      instructions per particle-step of Firn and of refmpm under the same tool.
# Usage: sh bench/profile.sh [BUILD_DIR] [--no-callgrind]
# Environment: GRID (64), STEPS (30), CG_GRID (32), CG_STEPS (10), MPIRUN,
#   CG_BUILD (build used for callgrind, default BUILD_DIR-noavx512, configured if missing),
#   REF_SRC (bench/refmpm.cpp), PYTHON (python3).
set -eu

HERE=$(cd "$(dirname "$0")" && pwd)
BUILD=${1:-build}
CALLGRIND=1
[ "${2:-}" = "--no-callgrind" ] && CALLGRIND=0
BUILD=$(cd "$BUILD" && pwd)
FIRN=$BUILD/firn
SCENE=$HERE/neohookean_cube.toml
GRID=${GRID:-64}
STEPS=${STEPS:-30}
CG_GRID=${CG_GRID:-32}
CG_STEPS=${CG_STEPS:-10}
MPIRUN=${MPIRUN:-"mpirun --allow-run-as-root --oversubscribe --bind-to none"}
REF_SRC=${REF_SRC:-$HERE/refmpm.cpp}
PY=${PYTHON:-python3}  # standard library only
[ -x "$FIRN" ] || { echo "profile.sh: no firn at $FIRN" >&2; exit 2; }

# --set overrides for N cells per axis and S steps: dt = 0.3 dx / c (same rule as refmpm).
overrides() {
  "$PY" -c '
import math, sys
n, s = int(sys.argv[1]), int(sys.argv[2])
E, nu, rho = 1e5, 0.3, 1000.0
mu = E / (2 * (1 + nu)); la = E * nu / ((1 + nu) * (1 - 2 * nu))
dx = 1.0 / n; dt = 0.3 * dx / math.sqrt((la + 2 * mu) / rho)
print("--set domain.cell_size=%r --set time.dt=%r --set time.end=%r --set output.interval=0" % (dx, dt, s * dt))
' "$1" "$2"
}

TMP=$(mktemp -d "${TMPDIR:-/tmp}/firn-profile-XXXXXX")
echo "== PETSc -log_view: $GRID^3 cells, $STEPS steps, 1 rank ($FIRN)"
# shellcheck disable=SC2046
$MPIRUN -n 1 "$FIRN" "$SCENE" $(overrides "$GRID" "$STEPS") --output "$TMP/out" -log_view >"$TMP/log_view.txt" 2>&1 || {
  echo "profile.sh: firn failed, see $TMP/log_view.txt" >&2; tail -20 "$TMP/log_view.txt" >&2; exit 1; }
grep '^summary:' "$TMP/log_view.txt" || true
grep -E '^Time \(sec\):' "$TMP/log_view.txt" || true
# The event table header and Firn's events.
grep -E '^Event +Count' "$TMP/log_view.txt" | head -1 || true
grep -E '^ +Max Ratio' "$TMP/log_view.txt" | head -1 || true
grep -E '^Firn[A-Za-z0-9]+ ' "$TMP/log_view.txt" || echo "(no Firn events in the log)"
"$PY" -c '
import re, sys
text = open(sys.argv[1]).read()
m = re.search(r"^Time \(sec\):\s+(\S+)", text, re.M)
total = float(m.group(1)) if m else None
rows = []
for line in text.splitlines():
    f = line.split()
    if f and f[0].startswith("Firn") and len(f) > 4:
        rows.append((f[0], int(f[1]), float(f[3])))  # name, count, max time over ranks
if rows:
    s = sum(t for _, _, t in rows)
    print("\nFirn events, max time over ranks (s), per call (ms), share of the sum of Firn events:")
    for name, count, t in sorted(rows, key=lambda r: -r[2]):
        print("  %-16s %6d calls %9.4f s %9.2f ms %5.1f%%" % (name, count, t, 1e3 * t / count, 100 * t / s if s else 0))
    print("  %-16s %6s       %9.4f s%s" % ("sum", "", s, "   (run total %.4f s)" % total if total else ""))
' "$TMP/log_view.txt"

if [ "$CALLGRIND" = 1 ]; then
  if ! command -v valgrind >/dev/null; then echo "profile.sh: valgrind not installed, skipping callgrind"; exit 0; fi
  # Valgrind 3.19 cannot decode AVX-512 (SIGILL on the first EVEX instruction), which
  # -march=native emits on AVX-512 CPUs: profile a second build with AVX-512 off (AVX2 code).
  CG_BUILD=${CG_BUILD:-$BUILD-noavx512}
  if [ ! -x "$CG_BUILD/firn" ]; then
    echo
    echo "== configuring $CG_BUILD (-march=native -mno-avx512f) for callgrind"
    { cmake -S "$HERE/.." -B "$CG_BUILD" -DCMAKE_BUILD_TYPE=Release -DFIRN_BUILD_TESTS=OFF -DFIRN_NATIVE=OFF \
        "-DCMAKE_CXX_FLAGS=-march=native -mno-avx512f" && cmake --build "$CG_BUILD" -j2 --target firn; } \
      >"$TMP/cg_build.log" 2>&1 || {
      echo "profile.sh: callgrind build failed, see $TMP/cg_build.log" >&2; tail -20 "$TMP/cg_build.log" >&2; exit 1; }
  fi
  echo
  echo "== callgrind: $CG_GRID^3 cells, $CG_STEPS steps, 1 rank ($CG_BUILD/firn)"
  # shellcheck disable=SC2046
  $MPIRUN -n 1 valgrind --tool=callgrind --callgrind-out-file="$TMP/callgrind.firn" \
    "$CG_BUILD/firn" "$SCENE" $(overrides "$CG_GRID" "$CG_STEPS") --output "$TMP/cg_out" >"$TMP/callgrind.log" 2>&1 || {
    echo "profile.sh: callgrind run failed, see $TMP/callgrind.log" >&2; tail -20 "$TMP/callgrind.log" >&2; exit 1; }
  grep '^summary:' "$TMP/callgrind.log" || true
  echo "-- exclusive instruction counts, top functions"
  callgrind_annotate --inclusive=no "$TMP/callgrind.firn" 2>/dev/null | grep -E '^ *[0-9,]+ ' | head -25
  echo "-- inclusive instruction counts, top functions"
  callgrind_annotate --inclusive=yes "$TMP/callgrind.firn" 2>/dev/null | grep -E '^ *[0-9,]+ ' | head -25

  # The yardstick under the same tool and flags: instructions per particle-step side by side.
  if [ -f "$REF_SRC" ]; then
    g++ -O3 -march=native -mno-avx512f -std=c++17 -o "$TMP/refmpm-noavx512" "$REF_SRC"
    valgrind --tool=callgrind --callgrind-out-file="$TMP/callgrind.refmpm" \
      "$TMP/refmpm-noavx512" neohookean "$CG_GRID" "$CG_STEPS" >"$TMP/callgrind_ref.log" 2>&1 || true
    STEP_IR=$(callgrind_annotate --inclusive=yes "$TMP/callgrind.firn" 2>/dev/null |
      grep -E 'Simulation<[23]>::step\(double\)' | head -1 | awk '{gsub(",", "", $1); print $1}')
    "$PY" -c '
import sys
def total(path):
    try:
        for line in open(path):
            if line.startswith(("summary:", "totals:")):
                return int(line.split()[1])
    except OSError:
        pass
    return None
n, s = int(sys.argv[3]), int(sys.argv[4])
particles = (n // 2) ** 3 * 8
f, r = total(sys.argv[1]), total(sys.argv[2])
print("\n-- instructions per particle-step, %d particles x %d steps (whole run, setup included)" % (particles, s))
if f: print("  firn          %8.0f   (%d instructions)" % (f / (particles * s), f))
if len(sys.argv) > 5 and sys.argv[5]:
    st = int(sys.argv[5])
    print("  firn, step() %8.0f   (%d instructions in Simulation::step, inclusive)" % (st / (particles * s), st))
if r: print("  refmpm        %8.0f   (%d instructions)" % (r / (particles * s), r))
' "$TMP/callgrind.firn" "$TMP/callgrind.refmpm" "$CG_GRID" "$CG_STEPS" "${STEP_IR:-}"
  fi
fi
echo
echo "profile files kept in $TMP"
