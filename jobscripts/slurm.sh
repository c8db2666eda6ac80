#!/bin/bash
# Firn on a Slurm cluster.
#
#   sbatch jobscripts/slurm.sh [SCENE.toml] [firn arguments...]
#   sbatch --ntasks=64 --time=04:00:00 jobscripts/slurm.sh inputs/big.toml --set time.end=2.0
#
# Submit from the repository root (paths are relative to the submit directory). The #SBATCH
# lines below are defaults; options given to sbatch on the command line override them.
# Environment (optional; sbatch passes the submitting shell's environment by default):
#   FIRN_SCENE   scene file when no argument is given (default inputs/example.toml)
#   FIRN_RANKS   MPI ranks (default: the allocation's SLURM_NTASKS)
#   FIRN_OUTPUT  output directory (default $SCRATCH/firn-JOBID, or ./out/firn-JOBID without SCRATCH)
#   FIRN         the executable (default build/firn)
#
#SBATCH --job-name=firn
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --time=01:00:00
#SBATCH --output=firn-%j.out
# Wall-time safety: 120 s before the time limit Slurm sends SIGTERM to this batch shell (B:),
# which stops Firn cleanly below and reports where the output is (on SIGTERM Firn finishes the
# step, writes a last frame at that time and exits with status 4). Firn writes every frame to a
# temporary file and renames it, and rewrites particles.xmf the same way, so whatever moment the
# run is stopped (even by the hard kill at the limit), every frame listed in particles.xmf is
# complete and readable, and diagnostics.csv holds every row up to then.
# Restarting from a checkpoint is NOT implemented yet (a later feature): a stopped run cannot be
# continued; re-run it with a longer --time, or a shorter time.end.
#SBATCH --signal=B:TERM@120

set -uo pipefail

# Your site's modules (examples; names differ between clusters):
# module load gcc/12 openmpi/4.1 petsc/3.18 hdf5/1.10-mpi eigen/3.4
# export PKG_CONFIG_PATH=$PETSC_DIR/$PETSC_ARCH/lib/pkgconfig:${PKG_CONFIG_PATH:-}

cd "${SLURM_SUBMIT_DIR:-.}"
scene=${1:-${FIRN_SCENE:-inputs/example.toml}}
[ $# -gt 0 ] && shift
ranks=${FIRN_RANKS:-${SLURM_NTASKS:-1}}
out=${FIRN_OUTPUT:-${SCRATCH:-$PWD/out}/firn-${SLURM_JOB_ID:-manual}}
firn=${FIRN:-build/firn}

echo "firn job ${SLURM_JOB_ID:-?} on $(hostname): $ranks ranks, scene $scene, output $out"

# srun in the background and `wait`, so the TERM trap runs as soon as the signal arrives
# (bash runs traps only between commands). srun passes the TERM on to every rank.
stopped=0 pid=""
trap 'stopped=1; echo "firn job: wall time nearly up, stopping firn (frames in $out stay readable)"
      [ -n "$pid" ] && kill -TERM "$pid" 2>/dev/null' TERM
# Open MPI under Slurm: --mpi=pmix (pmi2 fails with Debian's Open MPI).
srun --mpi=pmix -n "$ranks" "$firn" "$scene" "$@" --output "$out" &
pid=$!
wait "$pid"; status=$?
if [ "$stopped" = 1 ]; then
  wait "$pid"  # the first wait returned when the trap ran; let srun and the ranks finish
  echo "firn job: stopped before time.end; frames written so far are in $out (no restart yet)"
  exit 143
fi

# Copy results from scratch to permanent storage here if your site needs it, e.g.
# rsync -a "$out/" "$SLURM_SUBMIT_DIR/results/$(basename "$out")/"
echo "firn job: exit status $status (0 ok, 1 bad input, 2 a step blew up, 3 internal error); output in $out"
exit "$status"
