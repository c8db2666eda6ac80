#!/usr/bin/env bash
# Firn set-up on a fresh Debian 12 machine, in one command:
#   bash setup.sh           install what is missing, build (Release), run the default scene on 2 ranks
#   bash setup.sh --test    the same set-up plus ParaView and Xvfb, then the whole test suite (CTest,
#                           2-rank and ParaView tests included; results also in BUILD_DIR/ctest-junit.xml)
#   bash setup.sh --scene inputs/NAME.toml [--ranks N]   run another scene
# Environment: BUILD_DIR (default build), JOBS (default nproc), FIRN_SKIP_INSTALL=1 (modules).
set -euo pipefail
cd "$(dirname "$0")"

mode=run scene=inputs/example.toml ranks=2
while [ $# -gt 0 ]; do
  case "$1" in
    --test) mode=test ;;
    --scene) scene="$2"; shift ;;
    --ranks) ranks="$2"; shift ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    *) echo "setup.sh: unknown argument $1 (allowed: --test, --scene FILE, --ranks N)" >&2; exit 2 ;;
  esac
  shift
done
build=${BUILD_DIR:-build}
jobs=${JOBS:-$(nproc)}

# 1. Debian packages (skipped when all are present, or on a cluster with FIRN_SKIP_INSTALL=1).
packages=(build-essential cmake pkg-config libopenmpi-dev openmpi-bin petsc-dev libeigen3-dev
          libhdf5-openmpi-dev hdf5-tools libtomlplusplus-dev libgtest-dev
          python3-h5py python3-numpy python3-matplotlib)
# The tests also open output in ParaView and render it headless (pvbatch under xvfb-run).
# python3-paraview (pvpython, pvbatch's Python, `import paraview` in /usr/bin/python3) is only a
# recommendation of paraview, which --no-install-recommends leaves out.
if [ "$mode" = test ]; then
  packages+=(paraview python3-paraview xvfb xauth)
fi
if [ "${FIRN_SKIP_INSTALL:-0}" != 1 ]; then
  missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}"
    sudo_cmd=""; [ "$(id -u)" = 0 ] || sudo_cmd=sudo
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
fi

# 2. Configure and build (Release).
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release
cmake --build "$build" -j "$jobs"

# 3. mpirun as root needs explicit permission; more ranks than cores needs oversubscription.
mpirun_flags=(--oversubscribe --bind-to none)
if [ "$(id -u)" = 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi

if [ "$mode" = test ]; then
  # Two suites' worth of parallel jobs on two cores is fine: the MPI tests are unbound.
  # ctest-junit.xml: every test's result, skipped ones marked (.ci/run fails on those).
  cd "$build"
  rm -f ctest-junit.xml
  ctest --output-on-failure -j "$jobs" --timeout 900 --output-junit "$PWD/ctest-junit.xml"
else
  mpirun "${mpirun_flags[@]}" -n "$ranks" "$build/firn" "$scene"
  echo "setup: output in $(sed -n 's/^directory *= *"\(.*\)".*/\1/p' "$scene" | head -1) (open particles.xmf in ParaView)"
fi
