#!/bin/bash
# Firn on a PBS Pro / OpenPBS (or Torque) cluster.
#
#   qsub jobscripts/pbs.sh
#   qsub -l select=2:ncpus=32:mpiprocs=32 -l walltime=04:00:00 \
#        -v FIRN_SCENE=inputs/big.toml,FIRN_ARGS="--set time.end=2.0" jobscripts/pbs.sh
#
# Submit from the repository root (paths are relative to it). qsub passes no arguments to the
# script, so everything comes through -v (or the environment with -V):
#   FIRN_SCENE   scene file (default inputs/example.toml)
#   FIRN_ARGS    extra firn arguments, split on spaces (e.g. "--set time.end=2.0 -log_view")
#   FIRN_RANKS   MPI ranks (default: the number of lines of $PBS_NODEFILE, one per mpiproc)
#   FIRN_OUTPUT  output directory (default $SCRATCH/firn-JOBID, or ./out/firn-JOBID without SCRATCH)
#   FIRN         the executable (default build/firn)
#
#PBS -N firn
#PBS -l select=1:ncpus=4:mpiprocs=4
#PBS -l walltime=01:00:00
#PBS -j oe
#PBS -o firn.out
# Torque instead: #PBS -l nodes=1:ppn=4
#
# Wall-time safety: at the limit PBS sends SIGTERM, then SIGKILL after the server's kill_delay.
# Firn writes every frame to a temporary file and renames it, and rewrites particles.xmf the same
# way, so however the run is stopped, every frame listed in particles.xmf is complete and
# readable, and diagnostics.csv holds every row up to then. Restarting from a checkpoint is NOT
# implemented yet (a later feature): re-run with a longer walltime, or a shorter time.end.

set -uo pipefail

# Your site's modules (examples; names differ between clusters):
# module load gcc/12 openmpi/4.1 petsc/3.18 hdf5/1.10-mpi eigen/3.4
# export PKG_CONFIG_PATH=$PETSC_DIR/$PETSC_ARCH/lib/pkgconfig:${PKG_CONFIG_PATH:-}

cd "${PBS_O_WORKDIR:-.}"
scene=${FIRN_SCENE:-inputs/example.toml}
read -r -a args <<< "${FIRN_ARGS:-}"
if [ -n "${FIRN_RANKS:-}" ]; then ranks=$FIRN_RANKS
elif [ -n "${PBS_NODEFILE:-}" ]; then ranks=$(wc -l < "$PBS_NODEFILE")
else ranks=1; fi
job=${PBS_JOBID:-manual}
out=${FIRN_OUTPUT:-${SCRATCH:-$PWD/out}/firn-${job%%.*}}
firn=${FIRN:-build/firn}

echo "firn job $job on $(hostname): $ranks ranks, scene $scene, output $out"

# mpiexec in the background and `wait`, so the TERM trap runs as soon as the signal arrives.
stopped=0 pid=""
trap 'stopped=1; echo "firn job: terminated, stopping firn (frames in $out stay readable)"
      [ -n "$pid" ] && kill -TERM "$pid" 2>/dev/null' TERM
# Open MPI built with PBS (tm) support places the ranks on $PBS_NODEFILE's hosts by itself;
# otherwise add: --hostfile "$PBS_NODEFILE"
mpiexec -n "$ranks" "$firn" "$scene" "${args[@]}" --output "$out" &
pid=$!
wait "$pid"; status=$?
if [ "$stopped" = 1 ]; then
  wait "$pid"
  echo "firn job: stopped before time.end; frames written so far are in $out (no restart yet)"
  exit 143
fi

# Copy results from scratch to permanent storage here if your site needs it, e.g.
# rsync -a "$out/" "$PBS_O_WORKDIR/results/$(basename "$out")/"
echo "firn job: exit status $status (0 ok, 1 bad input, 2 a step blew up, 3 internal error); output in $out"
exit "$status"
