#!/bin/bash
# Firn on a PBS Pro / OpenPBS (or Torque) cluster: one run as a chain of jobs, each continuing
# from the last checkpoint. The same as slurm.sh, with qsub and mpiexec (not tested on a real PBS).
#
#   qsub jobscripts/pbs.sh
#   qsub -l select=2:ncpus=32:mpiprocs=32 -l walltime=04:00:00 \
#        -v FIRN_SCENE=inputs/big.toml,FIRN_ARGS="--set time.end=2.0" jobscripts/pbs.sh
#
# Submit from the repository root (paths are relative to it). qsub passes no arguments to the
# script, so everything comes through -v (or the environment with -V).
#
# Each job runs  mpiexec -n RANKS firn SCENE ARGS --output OUT --restart auto --max-wall B
#   --restart auto  continues from the newest complete checkpoint in OUT, or starts fresh;
#   --max-wall B    Firn stops at a step boundary before B seconds, writes a checkpoint and a last
#                   frame and exits 4. B = the job's remaining walltime minus a margin.
# When Firn exits 4 (stopped, resumable) and its checkpoint step advanced during this job, the
# script submits itself again with -W depend=afterany:THIS_JOB (same script, variables and
# resources), up to FIRN_MAX_CHAIN jobs. The chain's record is OUT/firn_chain.txt.
#
# Environment:
#   FIRN_SCENE        scene file (default inputs/example.toml)
#   FIRN_ARGS         extra firn arguments, split on spaces (e.g. "--set time.end=2.0 -log_view")
#   FIRN_RANKS        MPI ranks (default: the number of lines of $PBS_NODEFILE, one per mpiproc)
#   FIRN_OUTPUT       output directory, the same for every job of the chain (default
#                     $SCRATCH/firn-SCENENAME, or ./out/firn-SCENENAME without SCRATCH; SCENENAME is
#                     the scene file's name without .toml). Use one directory per run: a new chain
#                     in a directory that holds checkpoints continues from them.
#   FIRN              the executable (default build/firn)
#   FIRN_MAX_CHAIN    most jobs in a chain, this one included (default 20)
#   FIRN_WALL_MARGIN  seconds of the job's remaining walltime kept back from Firn's budget
#                     (default max(60, 5 % of the remaining time), at most 900)
#   FIRN_MAX_WALL     Firn's budget in seconds instead; "none": no --max-wall
#   FIRN_QSUB_ARGS    more qsub options for the resubmitted jobs, split on spaces
#   FIRN_JOBSCRIPT    the script to resubmit (default: this job's copy of it, $0)
#   FIRN_CHAIN_JOB    set by the resubmission: the job's place in the chain (1 when unset)
# The resubmitted job gets this job's walltime, select (or Torque nodes), queue, account and job
# name (from qstat -f), the FIRN_* variables above and this script's #PBS lines.
#
# Exit status: Firn's (0 finished, 1 bad input, 2 a step blew up, 3 internal error, 4 stopped and
# resumable: the chain continues if the job was resubmitted).
#
#PBS -N firn
#PBS -l select=1:ncpus=4:mpiprocs=4
#PBS -l walltime=01:00:00
#PBS -j oe
# Each job's console output: PBS's default, firn.oJOBID in the submit directory (one per job).
# Torque instead: #PBS -l nodes=1:ppn=4
#
# At the walltime limit PBS sends SIGTERM to the job's processes, then SIGKILL after the server's
# kill_delay. Firn's --max-wall budget normally stops it before then. If the SIGTERM comes first,
# the ranks get it from PBS and this shell does not pass it on (a second TERM makes Firn exit at
# once, without its checkpoint). Firn writes every frame and checkpoint to a temporary name and
# renames it when complete, so a hard kill leaves the previous checkpoint and every listed frame
# readable.

set -uo pipefail

# Your site's modules (examples; names differ between clusters):
# module load gcc/12 openmpi/4.1 petsc/3.18 hdf5/1.10-mpi eigen/3.4
# export PKG_CONFIG_PATH=$PETSC_DIR/$PETSC_ARCH/lib/pkgconfig:${PKG_CONFIG_PATH:-}

cd "${PBS_O_WORKDIR:-.}" || exit 1
scene=${FIRN_SCENE:-inputs/example.toml}
read -r -a args <<< "${FIRN_ARGS:-}"
if [ -n "${FIRN_RANKS:-}" ]; then ranks=$FIRN_RANKS
elif [ -n "${PBS_NODEFILE:-}" ]; then ranks=$(wc -l < "$PBS_NODEFILE")
else ranks=1; fi
name=$(basename "$scene" .toml)
out=${FIRN_OUTPUT:-${SCRATCH:-$PWD/out}/firn-$name}
case $out in /*) ;; *) out=$PWD/$out ;; esac
firn=${FIRN:-build/firn}
job=${PBS_JOBID:-}
chain_job=${FIRN_CHAIN_JOB:-1}
max_chain=${FIRN_MAX_CHAIN:-20}
state=$out/firn_chain.txt

say() { echo "firn job ${job:-?}: $*"; }
record() { mkdir -p "$out" && echo "job=${job:-none} chain_job=$chain_job $* date=$(date -u +%FT%TZ)" >> "$state"; }

# Seconds from [D-]H:M:S / M:S or plain seconds.
to_seconds() {
  local t=$1 d=0 h=0 m=0 s=0
  [[ $t =~ ^[0-9]+$ ]] && { echo $((10#$t)); return 0; }
  [[ $t =~ ^([0-9]+-)?[0-9:]+$ ]] || return 1
  if [[ $t == *-* ]]; then d=${t%%-*}; t=${t#*-}; fi
  IFS=: read -r -a f <<< "$t"
  case ${#f[@]} in
    3) h=${f[0]} m=${f[1]} s=${f[2]} ;;
    2) m=${f[0]} s=${f[1]} ;;
    *) return 1 ;;
  esac
  echo $(( ((10#$d * 24 + 10#$h) * 60 + 10#$m) * 60 + 10#$s ))
}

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

# qstat -f, continuation lines joined; one attribute's value.
info=""
[ -n "$job" ] && info=$(qstat -f "$job" 2>/dev/null | sed -e ':a' -e 'N' -e '$!ba' -e 's/\n\t//g')
attr() { local v; v=$(sed -n "s/^ *$1 = //p" <<< "$info" | head -1); [ -n "$v" ] && echo "$v"; }

has_arg() { local a; for a in "${@:2}"; do [[ $a == "$1" || $a == "$1="* ]] && return 0; done; return 1; }
extra=()
has_arg --restart "${args[@]}" || extra+=(--restart auto)
budget="none"
if ! has_arg --max-wall "${args[@]}"; then
  if [ -n "${FIRN_MAX_WALL:-}" ]; then
    budget=$FIRN_MAX_WALL
  else
    # The walltime limit (PBS_WALLTIME, seconds, where the server sets it; else qstat -f) minus
    # what the job has used so far (about nothing: this script starts with the job).
    limit=""
    [ -n "${PBS_WALLTIME:-}" ] && limit=$(to_seconds "$PBS_WALLTIME")
    [ -n "$limit" ] || limit=$(to_seconds "$(attr Resource_List.walltime)")
    if [ -n "$limit" ]; then
      used=$(to_seconds "$(attr resources_used.walltime)") || used=0
      left=$(( limit - used ))
      margin=${FIRN_WALL_MARGIN:-$(( left / 20 > 60 ? (left / 20 < 900 ? left / 20 : 900) : 60 ))}
      budget=$(( left - margin ))
      say "time left ${left} s, margin ${margin} s: firn's budget is ${budget} s"
      if [ "$budget" -lt 1 ]; then
        say "error: no time for firn (remaining ${left} s, margin ${margin} s; see FIRN_WALL_MARGIN)"
        record "event=end status=1 step=$(checkpoint_step) action=no-time"
        exit 1
      fi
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

# mpiexec in the background and `wait`, so that a TERM to this shell (qdel, the walltime limit)
# only runs the trap, which does not pass it on (see above); the script goes on waiting, and then
# does not resubmit, so that qdel ends the chain.
term=0 pid=""
trap 'term=1; say "SIGTERM to the batch shell (qdel, or the walltime limit); waiting for firn to stop"' TERM
# Open MPI built with PBS (tm) support places the ranks on $PBS_NODEFILE's hosts by itself;
# otherwise add: --hostfile "$PBS_NODEFILE"
mpiexec -n "$ranks" "$firn" "$scene" "${args[@]}" --output "$out" "${extra[@]}" &
pid=$!
while :; do
  wait "$pid"; status=$?
  kill -0 "$pid" 2>/dev/null || break
done
end_step=$(checkpoint_step)

# Copy results from scratch to permanent storage here if your site needs it, e.g.
# rsync -a "$out/" "$PBS_O_WORKDIR/results/$(basename "$out")/"

case $status in
  0) say "finished (time.end reached); output in $out"
     record "event=end status=0 step=$end_step action=finished"
     exit 0 ;;
  4) ;;
  *) say "failed with status $status (1 bad input, 2 a step blew up, 3 internal error); not resubmitting; output in $out"
     record "event=end status=$status step=$end_step action=failed"
     exit "$status" ;;
esac

say "stopped with a checkpoint at step $end_step (this job started at step $start_step)"
if [ "$term" = 1 ]; then
  # A cancelled job must not come back; at the time limit firn's budget should have come first.
  say "the batch shell got SIGTERM (qdel, or the walltime limit): not resubmitting; submit again to continue from step $end_step (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=terminated"
  exit 4
fi
if [ "$end_step" -le "$start_step" ]; then
  say "no progress in this job: not resubmitting (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=no-progress"
  exit 4
fi
if [ -z "$job" ]; then
  say "not in a PBS job: not resubmitting; continue with the same command (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=not-resubmitted"
  exit 4
fi
if [ "$chain_job" -ge "$max_chain" ]; then
  say "chain cap reached ($chain_job jobs, FIRN_MAX_CHAIN=$max_chain): not resubmitting; submit again to continue from step $end_step (checkpoints in $out)"
  record "event=end status=4 step=$end_step action=chain-cap"
  exit 4
fi

# The same resources as this job, from qstat -f.
opts=(-W "depend=afterany:$job")
v=$(attr Resource_List.walltime) && opts+=(-l "walltime=$v")
if v=$(attr Resource_List.select); then opts+=(-l "select=$v")
elif v=$(attr Resource_List.nodes); then opts+=(-l "nodes=$v"); fi
v=$(attr queue) && opts+=(-q "$v")
v=$(attr Account_Name) && opts+=(-A "$v")
v=$(attr Job_Name) && opts+=(-N "$v")
read -r -a more <<< "${FIRN_QSUB_ARGS:-}"
# The variables by name only: qsub takes their values from its environment (values may hold
# commas, which -v NAME=VALUE lists cannot).
export FIRN_CHAIN_JOB=$((chain_job + 1)) FIRN_OUTPUT="$out" FIRN_SCENE="$scene"
vars=FIRN_CHAIN_JOB,FIRN_OUTPUT,FIRN_SCENE
for v in FIRN_ARGS FIRN_RANKS FIRN FIRN_MAX_CHAIN FIRN_WALL_MARGIN FIRN_MAX_WALL FIRN_QSUB_ARGS FIRN_JOBSCRIPT; do
  [ -n "${!v+x}" ] && { export "${v?}"; vars+=,$v; }
done
# $0 is the job's copy of the script where PBS runs it from a file; some set-ups feed it on stdin.
script=${FIRN_JOBSCRIPT:-$0}
[ -f "$script" ] || script=$PWD/jobscripts/pbs.sh
next=$(qsub "${opts[@]}" -v "$vars" "${more[@]}" "$script")
sub=$?
if [ "$sub" != 0 ] || [ -z "$next" ]; then
  say "resubmission failed (qsub ${opts[*]} -v $vars ${more[*]} $script); submit again to continue from step $end_step"
  record "event=end status=4 step=$end_step action=resubmit-failed"
  exit 4
fi
say "resubmitted as job $next (chain job $((chain_job + 1)) of at most $max_chain), to continue from step $end_step"
record "event=end status=4 step=$end_step action=resubmitted next=$next"
exit 4
