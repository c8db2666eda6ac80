#!/bin/bash
# Firn on a Slurm cluster: one run as a chain of jobs, each continuing from the last checkpoint.
#
#   sbatch jobscripts/slurm.sh [SCENE.toml] [firn arguments...]
#   sbatch --ntasks=64 --time=04:00:00 jobscripts/slurm.sh inputs/big.toml --set time.end=2.0
#
# Submit from the repository root (paths are relative to the submit directory). The #SBATCH
# lines below are defaults; options given to sbatch on the command line override them.
#
# Each job runs  srun --mpi=pmix -n RANKS firn SCENE ARGS --output OUT --restart auto --max-wall B
#   --restart auto  continues from the newest complete checkpoint in OUT, or starts fresh;
#   --max-wall B    Firn stops at a step boundary before B seconds, writes a checkpoint and a last
#                   frame and exits 4. B = the job's remaining time (squeue %L) minus a margin.
# When Firn exits 4 (stopped, resumable) and its checkpoint step advanced during this job, the
# script submits itself again with --dependency=afterany:THIS_JOB (same script, arguments and
# allocation), up to FIRN_MAX_CHAIN jobs. The chain's record is OUT/firn_chain.txt.
#
# Environment (optional; sbatch passes the submitting shell's environment by default, and every
# job of the chain passes it on):
#   FIRN_SCENE        scene file when no argument is given (default inputs/example.toml)
#   FIRN_RANKS        MPI ranks (default: the allocation's SLURM_NTASKS)
#   FIRN_OUTPUT       output directory, the same for every job of the chain (default
#                     $SCRATCH/firn-SCENENAME, or ./out/firn-SCENENAME without SCRATCH; SCENENAME is
#                     the scene file's name without .toml). Use one directory per run: a new chain
#                     in a directory that holds checkpoints continues from them.
#   FIRN              the executable (default build/firn)
#   FIRN_MAX_CHAIN    most jobs in a chain, this one included (default 20)
#   FIRN_WALL_MARGIN  seconds of the job's remaining time kept back from Firn's budget, for the
#                     srun start-up, the end of the run and the resubmission (default
#                     max(60, 5 % of the remaining time), at most 900)
#   FIRN_MAX_WALL     Firn's budget in seconds instead of the remaining time minus the margin;
#                     "none": no --max-wall (the job then relies on the signal below)
#   FIRN_SBATCH_ARGS  more sbatch options for the resubmitted jobs, split on spaces
#   FIRN_JOBSCRIPT    the script to resubmit (default: this job's copy of it, $0)
#   FIRN_CHAIN_JOB    set by the resubmission: the job's place in the chain (1 when unset)
#   SBATCH_*          sbatch's own input variables (SBATCH_OUTPUT, SBATCH_SIGNAL, ...) reach every
#                     job of the chain
# The resubmitted job gets this job's --time, --ntasks, --nodes, --cpus-per-task, --partition,
# --account, --qos, --reservation, --job-name, --output and --error (from scontrol show job; in
# the output file names the job id becomes %j again) and this script's #SBATCH lines; give any
# other sbatch option that must last through the chain in FIRN_SBATCH_ARGS or as an SBATCH_*
# variable.
#
# Exit status: Firn's (0 finished, 1 bad input, 2 a step blew up, 3 internal error, 4 stopped and
# resumable: the chain continues if the job was resubmitted), so `sbatch --wait` shows it.
#
#SBATCH --job-name=firn
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --time=01:00:00
#SBATCH --output=firn-%j.out
# The signal: 120 s before the time limit Slurm sends SIGTERM to the tasks of the running job
# step, i.e. to every Firn rank (no "B:": with B: it would go to this batch shell only, and
# passing it on to srun makes srun kill the ranks at once). On SIGTERM Firn finishes the step,
# writes a checkpoint and a last frame and exits 4, like at the end of its --max-wall budget,
# which normally comes first; the signal is the fallback. Slurm's timing is not exact: it may
# arrive up to a minute earlier.
#SBATCH --signal=TERM@120

set -uo pipefail

# Your site's modules (examples; names differ between clusters):
# module load gcc/12 openmpi/4.1 petsc/3.18 hdf5/1.10-mpi eigen/3.4
# export PKG_CONFIG_PATH=$PETSC_DIR/$PETSC_ARCH/lib/pkgconfig:${PKG_CONFIG_PATH:-}

cd "${SLURM_SUBMIT_DIR:-.}" || exit 1
args=("$@")   # the script's arguments as given, for the resubmission
scene=${1:-${FIRN_SCENE:-inputs/example.toml}}
[ $# -gt 0 ] && shift
ranks=${FIRN_RANKS:-${SLURM_NTASKS:-1}}
name=$(basename "$scene" .toml)
out=${FIRN_OUTPUT:-${SCRATCH:-$PWD/out}/firn-$name}
case $out in /*) ;; *) out=$PWD/$out ;; esac
firn=${FIRN:-build/firn}
job=${SLURM_JOB_ID:-}
chain_job=${FIRN_CHAIN_JOB:-1}       # this job's place in the chain (set by the resubmission)
max_chain=${FIRN_MAX_CHAIN:-20}
state=$out/firn_chain.txt

say() { echo "firn job ${job:-?}: $*"; }
record() { mkdir -p "$out" && echo "job=${job:-none} chain_job=$chain_job $* date=$(date -u +%FT%TZ)" >> "$state"; }

# Seconds from Slurm's [D-]H:M:S / M:S forms; nothing for UNLIMITED, INVALID, NOT_SET.
to_seconds() {
  local t=$1 d=0 h=0 m=0 s=0
  [[ $t =~ ^([0-9]+-)?[0-9:]+$ ]] || return 1
  if [[ $t == *-* ]]; then d=${t%%-*}; t=${t#*-}; fi
  IFS=: read -r -a f <<< "$t"
  case ${#f[@]} in
    3) h=${f[0]} m=${f[1]} s=${f[2]} ;;
    2) if [ "$d" != 0 ]; then h=${f[0]} m=${f[1]}; else m=${f[0]} s=${f[1]}; fi ;;
    1) if [ "$d" != 0 ]; then h=${f[0]}; else m=${f[0]}; fi ;;
    *) return 1 ;;
  esac
  echo $(( ((10#$d * 24 + 10#$h) * 60 + 10#$m) * 60 + 10#$s ))
}

# The newest checkpoint's step from the names checkpoint_NNNNNN.h5 (Firn gives a checkpoint its
# name only when it is complete); -1 when there is none.
checkpoint_step() {
  local f n best=-1
  for f in "$out"/checkpoint_[0-9][0-9][0-9][0-9][0-9][0-9]*.h5; do
    [ -e "$f" ] || continue
    n=${f##*/checkpoint_}; n=${n%.h5}
    [[ $n =~ ^[0-9]+$ ]] || continue
    (( 10#$n > best )) && best=$((10#$n))
  done
  echo "$best"
}

# Firn's wall-time budget: the remaining time minus the margin.
has_arg() { local a; for a in "${@:2}"; do [[ $a == "$1" || $a == "$1="* ]] && return 0; done; return 1; }
extra=()
has_arg --restart "$@" || extra+=(--restart auto)
budget="none"
if ! has_arg --max-wall "$@"; then
  if [ -n "${FIRN_MAX_WALL:-}" ]; then
    budget=$FIRN_MAX_WALL
  elif [ -n "$job" ] && left=$(to_seconds "$(squeue -h -j "$job" -o %L 2>/dev/null)"); then
    margin=${FIRN_WALL_MARGIN:-$(( left / 20 > 60 ? (left / 20 < 900 ? left / 20 : 900) : 60 ))}
    budget=$(( left - margin ))
    say "time left ${left} s, margin ${margin} s: firn's budget is ${budget} s"
    if [ "$budget" -lt 1 ]; then
      say "error: no time for firn (remaining ${left} s, margin ${margin} s; see FIRN_WALL_MARGIN)"
      record "event=end status=1 step=$(checkpoint_step) action=no-time"
      exit 1
    fi
  fi
  [ "$budget" = none ] || extra+=(--max-wall "$budget")
fi

start_step=$(checkpoint_step)
say "on $(hostname): $ranks ranks, scene $scene, chain job $chain_job of at most $max_chain"
say "output and checkpoints in $out (chain record $state)"
if [ "$start_step" -ge 0 ]; then say "continuing from the checkpoint at step $start_step"
else say "no checkpoint yet: starting from the beginning"; fi
record "event=start step=$start_step"

# srun in the background and `wait`, so that the batch shell stays responsive: scancel, and the
# time limit itself, send TERM to this shell too (and to the ranks, which stop with a checkpoint
# within Slurm's KillWait). The trap only notes it and the script goes on waiting; it then does
# not resubmit, so that scancel ends the chain.
term=0 pid=""
trap 'term=1; say "SIGTERM to the batch shell (scancel, or the time limit); waiting for firn to stop"' TERM
# Open MPI under Slurm: --mpi=pmix (pmi2 fails with Debian's Open MPI).
srun --mpi=pmix -n "$ranks" "$firn" "$scene" "$@" --output "$out" "${extra[@]}" &
pid=$!
while :; do
  wait "$pid"; status=$?
  # wait returns > 128 when a trapped signal interrupted it; srun is then still running.
  kill -0 "$pid" 2>/dev/null || break
done
end_step=$(checkpoint_step)

# Copy results from scratch to permanent storage here if your site needs it, e.g.
# rsync -a "$out/" "$SLURM_SUBMIT_DIR/results/$(basename "$out")/"

case $status in
  0) say "finished (time.end reached); output in $out"
     record "event=end status=0 step=$end_step action=finished"
     exit 0 ;;
  4) ;;
  *) say "failed with status $status (1 bad input, 2 a step blew up, 3 internal error); not resubmitting; output in $out"
     record "event=end status=$status step=$end_step action=failed"
     exit "$status" ;;
esac

# Stopped and resumable (4).
say "stopped with a checkpoint at step $end_step (this job started at step $start_step)"
if [ "$term" = 1 ]; then
  # A cancelled job must not come back; at the time limit firn's budget should have come first.
  say "the batch shell got SIGTERM (scancel, or the time limit): not resubmitting; submit again to continue from step $end_step (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=terminated"
  exit 4
fi
if [ "$end_step" -le "$start_step" ]; then
  say "no progress in this job: not resubmitting (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=no-progress"
  exit 4
fi
if [ -z "$job" ]; then
  say "not in a Slurm job: not resubmitting; continue with the same command (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=not-resubmitted"
  exit 4
fi
if [ "$chain_job" -ge "$max_chain" ]; then
  say "chain cap reached ($chain_job jobs, FIRN_MAX_CHAIN=$max_chain): not resubmitting; submit again to continue from step $end_step (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=chain-cap"
  exit 4
fi

# The same allocation as this job: its options from scontrol (command-line options included).
info=$(scontrol show job -o "$job" 2>/dev/null)
field() { local v; v=$(grep -o " $1=[^ ]*" <<< " $info" | head -1); v=${v#*=}; [[ -n $v && $v != "(null)" ]] && echo "$v"; }
opts=(--dependency="afterany:$job")
v=$(field TimeLimit) && [[ $v =~ ^[0-9:-]+$|^UNLIMITED$ ]] && opts+=(--time="$v")
v=$(field NumTasks) && opts+=(--ntasks="$v")
v=$(field NumNodes) && opts+=(--nodes="$v")
v=$(field CPUs/Task) && opts+=(--cpus-per-task="$v")
v=$(field Partition) && opts+=(--partition="$v")
v=$(field Account) && opts+=(--account="$v")
v=$(field QOS) && opts+=(--qos="$v")
v=$(field Reservation) && opts+=(--reservation="$v")
v=$(field JobName) && opts+=(--job-name="$v")
# An --output / --error other than the script's firn-%j.out: this job's file name with its job id
# turned back into %j.
pattern() { local d=${1%/*} b=${1##*/}; [[ $b == *"$job"* ]] && b=${b%"$job"*}%j${b##*"$job"}; echo "$d/$b"; }
o=$(field StdOut) && [ "$o" != "$PWD/firn-$job.out" ] && opts+=(--output="$(pattern "$o")")
v=$(field StdErr) && [ "$v" != "$o" ] && opts+=(--error="$(pattern "$v")")
read -r -a more <<< "${FIRN_SBATCH_ARGS:-}"
# This job's own copy of the script ($0, in Slurm's spool directory; FIRN_JOBSCRIPT to name
# another), with the same arguments. The new job gets this environment, but none of this job's
# SLURM_* variables (srun would take them for its own options) and no SBATCH_WAIT.
script=${FIRN_JOBSCRIPT:-$0}
clean=(env -u SBATCH_WAIT)
for v in $(compgen -e); do
  case $v in SLURM_CONF|SLURM_CLUSTERS) ;; SLURM_*) clean+=(-u "$v") ;; esac
done
next=$("${clean[@]}" FIRN_CHAIN_JOB=$((chain_job + 1)) FIRN_OUTPUT="$out" \
       sbatch --parsable "${opts[@]}" "${more[@]}" "$script" "${args[@]}")
sub=$?
next=${next%%;*}
if [ "$sub" != 0 ] || [ -z "$next" ]; then
  say "resubmission failed (sbatch ${opts[*]} ${more[*]} $script ${args[*]}); submit again to continue from step $end_step"
  record "event=end status=4 step=$end_step action=resubmit-failed"
  exit 4
fi
say "resubmitted as job $next (chain job $((chain_job + 1)) of at most $max_chain), to continue from step $end_step"
record "event=end status=4 step=$end_step action=resubmitted next=$next"
exit 4
