#!/usr/bin/env bash
# jobscripts/slurm.sh under a real Slurm: Slurm's signal reaches Firn's ranks, and a run done as a
# chain of 1-minute jobs ends with the same final frame as one uninterrupted run.
#
#   bash tests/slurm_chain.sh [FIRN]        # as root; FIRN defaults to build/firn
#
# Needs root, slurm-wlm (slurmctld, slurmd, the client commands, munge) and /usr/bin/python3 with
# h5py and numpy. It starts its own single-node Slurm in a temporary directory: munged with its
# own key and socket, slurmctld and slurmd with their own slurm.conf (SLURM_CONF; /etc/slurm is
# not touched) on ports SLURM_TEST_PORT and SLURM_TEST_PORT + 1 (default 6917, 6918), and stops
# every daemon it started by its process id when it exits, whatever happened.
#
# The steps, all on 2 ranks, in a 2-D scene (inputs/jelly_water.toml, shortened, finer particles)
# that takes 7 to 70 s of stepping here (the machine's load):
#   1. the reference: one uninterrupted run (a job: srun --mpi=pmix -n 2), timed;
#   2. the signal: one slurm.sh job (sbatch --time=1 --signal=TERM@40, FIRN_MAX_WALL=none,
#      FIRN_MAX_CHAIN=1, a time.end it cannot reach): Slurm's TERM must reach the ranks (not only
#      srun): Firn prints "stopped by a signal", writes a checkpoint, exits 4, and the batch
#      shell itself gets no TERM;
#   3. the chain: slurm.sh with sbatch --time=1 and FIRN_WALL_MARGIN set so that Firn's
#      --max-wall budget (the job's remaining time minus the margin) is about a quarter of the
#      reference's time plus 2 s (4 to 40 s). Each job stops on its budget with a checkpoint,
#      exits 4 and resubmits itself, and the next continues from that checkpoint, until the run
#      finishes. At least 2 jobs must run; each must start at the previous one's checkpoint step
#      and advance it;
#   4. the final frame (the highest-numbered particles_NNNNNN.h5) of the chain's output equals the
#      reference's, bit for bit (every dataset and attribute; particles matched by id, as in
#      tests/compare_frames.py). The other frames and diagnostics.csv are compared too and
#      reported.
# Exit status 0 when all holds, 1 otherwise (with the reason), 2 when something it needs is
# missing. Environment: SLURM_CHAIN_TIMEOUT (seconds for the chain, default 900),
# FIRN_WALL_MARGIN (instead of the computed margin), SLURM_TEST_PORT, KEEP=1 (keep the temporary
# directory; it is kept anyway when the test fails).
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
firn=$(realpath -m "${1:-$root/build/firn}")
timeout_s=${SLURM_CHAIN_TIMEOUT:-900}
port=${SLURM_TEST_PORT:-6917}
python=/usr/bin/python3
t_start=$(date +%s)

say() { echo "slurm_chain: $*"; }
fail() { say "FAIL: $*"; exit 1; }
missing() { say "cannot run: $*"; exit 2; }
elapsed() { echo $(( $(date +%s) - $1 )); }

[ "$(id -u)" = 0 ] || missing "run as root (the daemons and SlurmUser=root)"
for c in munged mungekey slurmctld slurmd sbatch squeue scontrol scancel sinfo srun; do
  command -v "$c" > /dev/null || missing "no $c (apt-get install -y slurm-wlm)"
done
[ -x "$firn" ] || missing "no firn executable at $firn"
"$firn" --help 2>&1 | grep -q -- '--restart' && "$firn" --help 2>&1 | grep -q -- '--max-wall' ||
  missing "$firn --help lists no --restart / --max-wall (checkpoint/restart is needed)"
"$python" -c 'import h5py, numpy' 2> /dev/null || missing "$python cannot import h5py and numpy"
for p in "$port" $((port + 1)); do
  if (exec 3<> "/dev/tcp/127.0.0.1/$p") 2> /dev/null; then
    missing "port $p is in use (another Slurm?); set SLURM_TEST_PORT"
  fi
done

tmp=$(mktemp -d /tmp/firn-slurm-chain.XXXXXX)
chmod 755 "$tmp"   # munged wants its socket directory (and the path to it) searchable by all
pids=()            # the daemons started, in start order

# Stop what this script started: jobs first (their slurmstepd and firn processes), then the
# daemons by their process ids, newest first.
cleanup() {
  local status=$? p i n left
  trap - EXIT INT TERM
  if [ -n "${SLURM_CONF:-}" ] && [ ${#pids[@]} -ge 2 ]; then
    mapfile -t left < <(squeue -h -o %i 2> /dev/null)
    [ ${#left[@]} -gt 0 ] && scancel --full "${left[@]}" 2> /dev/null
    for i in $(seq 30); do [ -z "$(squeue -h -o %i 2> /dev/null)" ] && break; sleep 1; done
  fi
  for (( i = ${#pids[@]} - 1; i >= 0; i-- )); do
    p=${pids[$i]}
    kill -TERM "$p" 2> /dev/null || continue
    for n in $(seq 50); do kill -0 "$p" 2> /dev/null || break; sleep 0.2; done
    kill -0 "$p" 2> /dev/null && kill -KILL "$p" 2> /dev/null
  done
  # Anything still running with this test's SLURM_CONF in its environment (a job step's
  # slurmstepd or tasks, once the daemons are gone) was started by this test too.
  for p in /proc/[0-9]*; do
    n=${p#/proc/}
    [ "$n" = $$ ] && continue
    if { tr '\0' '\n' < "$p/environ"; } 2> /dev/null | grep -qx "SLURM_CONF=$tmp/slurm.conf"; then
      kill -KILL "$n" 2> /dev/null && say "killed leftover process $n ($(cat "$p/comm" 2> /dev/null))"
    fi
  done
  [ ${#pids[@]} -gt 0 ] && say "stopped the daemons (pids ${pids[*]})"
  if [ "${KEEP:-0}" = 1 ] || [ "$status" != 0 ]; then
    say "kept $tmp (slurm logs in $tmp/log, job output in $tmp/job-*.out)"
  else
    rm -rf "$tmp"
  fi
  say "total $(elapsed "$t_start") s"
  exit "$status"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

# Wait for a pid file and echo the pid in it.
pid_from() {
  local i
  for i in $(seq 100); do [ -s "$1" ] && { cat "$1"; return 0; }; sleep 0.1; done
  return 1
}

# --- a single-node Slurm -----------------------------------------------------------------
t0=$(date +%s)
mkdir -p "$tmp/munge" "$tmp/socket" "$tmp/state" "$tmp/spool" "$tmp/log"
chmod 700 "$tmp/munge"; chmod 755 "$tmp/socket"
mungekey -c -k "$tmp/munge/munge.key" || fail "mungekey failed"
/usr/sbin/munged --key-file="$tmp/munge/munge.key" --socket="$tmp/socket/munge.socket" \
  --pid-file="$tmp/munge/munged.pid" --log-file="$tmp/log/munged.log" --seed-file="$tmp/munge/seed" ||
  fail "munged did not start: $(tail -n 3 "$tmp/log/munged.log")"
p=$(pid_from "$tmp/munge/munged.pid") || fail "munged wrote no pid file"
pids+=("$p")

host=$(hostname)
node=$(slurmd -C | head -1 | sed 's/ *RealMemory=[0-9]*//; s/ *UpTime=.*//')
[[ $node == NodeName=* ]] || fail "slurmd -C printed no NodeName line"
cat > "$tmp/slurm.conf" <<EOF
ClusterName=firntest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$tmp/socket/munge.socket
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
SwitchType=switch/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/filetxt
JobCompLoc=$tmp/jobcomp.txt
ReturnToService=2
InactiveLimit=0
KillWait=30
MinJobAge=600
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=firntest Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:4
EOF
export SLURM_CONF=$tmp/slurm.conf
/usr/sbin/slurmctld -f "$SLURM_CONF" || fail "slurmctld did not start"
p=$(pid_from "$tmp/slurmctld.pid") || fail "slurmctld wrote no pid file: $(tail -n 5 "$tmp/log/slurmctld.log")"
pids+=("$p")
/usr/sbin/slurmd -f "$SLURM_CONF" || fail "slurmd did not start"
p=$(pid_from "$tmp/slurmd.pid") || fail "slurmd wrote no pid file: $(tail -n 5 "$tmp/log/slurmd.log")"
pids+=("$p")
for i in $(seq 60); do
  [ "$(sinfo -h -o %t 2> /dev/null)" = idle ] && break
  sleep 0.5
done
[ "$(sinfo -h -o %t 2> /dev/null)" = idle ] || fail "the node is not idle: $(sinfo 2>&1)"
say "Slurm $(sinfo --version | cut -d' ' -f2) up in $(elapsed "$t0") s (munged, slurmctld, slurmd: pids ${pids[*]}; $tmp)"

# --- the scene -----------------------------------------------------------------------------
# jelly_water.toml: the jelly block hits the water at 0.14 s; finer particles (17860), about 12000
# steps to 1 s: 9 s of stepping on 2 ranks of an idle 2-core machine, several times that under
# load. 10 frames, diagnostics every step, a checkpoint only when stopped. Long enough that the
# stepping alone outlasts a chain job's budget (below), so the chain needs at least 2 jobs.
scene=$root/inputs/jelly_water.toml
sets=(--set time.end=1.0 --set output.interval=0.1 --set output.diagnostics_interval=1
      --set domain.cell_size=0.004)
export FIRN="$firn"
cd "$tmp" || fail "cd $tmp"

# --- 1. the reference ----------------------------------------------------------------------
# Under srun like the chain's jobs (a run under mpirun --oversubscribe was 2.5 times slower
# here), so its time measures what a job of the chain gets done.
t0=$(date +%s)
job=$(sbatch --parsable --ntasks=2 --output="$tmp/reference.log" \
  --wrap "srun --mpi=pmix -n 2 $(printf '%q ' "$firn" "$scene" "${sets[@]}") --output $tmp/reference") ||
  fail "sbatch failed: $job"
while [ -n "$(squeue -h -j "$job" -o %i 2> /dev/null)" ]; do
  [ "$(elapsed "$t0")" -lt "$timeout_s" ] || fail "the reference job $job is still there after $timeout_s s"
  sleep 1
done
t_ref=$(elapsed "$t0")
status=$(sed -n "s/^JobId=$job .* ExitCode=\([0-9]*\):.*/\1/p" "$tmp/jobcomp.txt")
[ "$status" = 0 ] || fail "the reference run (job $job) exited $status: $(tail -n 15 "$tmp/reference.log")"
say "reference run (job $job): $t_ref s, $(grep '^summary:' "$tmp/reference.log")"

# --- 2. one job stopped by Slurm's signal --------------------------------------------------
t0=$(date +%s)
sig_out=$tmp/signal
job=$(FIRN_OUTPUT=$sig_out FIRN_MAX_WALL=none FIRN_MAX_CHAIN=1 \
  sbatch --parsable --time=1 --signal=TERM@40 --ntasks=2 --output="$tmp/job-%j.out" \
  "$root/jobscripts/slurm.sh" "$scene" "${sets[@]}" --set time.end=10) || fail "sbatch failed: $job"
# (sbatch --wait would do, but it polls ever more slowly: up to 10 s late.)
while [ -n "$(squeue -h -j "$job" -o %i 2> /dev/null)" ]; do
  [ "$(elapsed "$t0")" -lt 300 ] || fail "the signal job $job is still there after 300 s: $(squeue 2>&1)"
  sleep 1
done
t_signal=$(elapsed "$t0")
status=$(sed -n "s/^JobId=$job .* ExitCode=\([0-9]*\):.*/\1/p" "$tmp/jobcomp.txt")
log=$tmp/job-$job.out
[ -f "$log" ] || fail "no output of the signal job $job"
say "signal job $job: exit $status after $t_signal s; its output:"
grep -v '^step ' "$log" | sed 's/^/    /'
[ "$status" = 4 ] || fail "the signal job exited $status, not 4 (stopped, resumable)"
grep -q 'stopped by a signal' "$log" || fail "firn did not report 'stopped by a signal': the TERM did not reach the ranks"
grep -q '^checkpoint: step=' "$log" || fail "no 'checkpoint: step=' line in the signal job's output"
grep -q 'SIGTERM to the batch shell' "$log" && fail "the batch shell got a TERM: the job ran into its time limit, it was not stopped by --signal"
grep -q 'chain cap reached' "$log" || fail "the signal job did not report the chain cap (FIRN_MAX_CHAIN=1)"
signal_step=$(sed -n 's/.*event=end status=4 step=\([0-9]*\) action=chain-cap.*/\1/p' "$sig_out/firn_chain.txt")
[ -n "$signal_step" ] && [ "$signal_step" -gt 0 ] || fail "no checkpoint step for the signal job in $sig_out/firn_chain.txt"

# --- 3. the chain --------------------------------------------------------------------------
# The budget: about a quarter of the reference's time, so that the run takes about 3 jobs. The
# remaining time squeue reports at a 1-minute job's start is 59 or 60 s.
budget=$(( t_ref / 4 + 2 )); [ "$budget" -lt 4 ] && budget=4; [ "$budget" -gt 40 ] && budget=40
margin=${FIRN_WALL_MARGIN:-$(( 59 - budget ))}
out=$tmp/chain
state=$out/firn_chain.txt
t0=$(date +%s)
# SBATCH_SIGNAL overrides the script's TERM@120 (at once in a 1-minute job) in every job of the
# chain: they stop on their --max-wall budget instead.
first=$(FIRN_OUTPUT=$out FIRN_WALL_MARGIN=$margin FIRN_MAX_CHAIN=30 SBATCH_SIGNAL=TERM@10 \
  sbatch --parsable --time=1 --ntasks=2 --output="$tmp/job-%j.out" \
  "$root/jobscripts/slurm.sh" "$scene" "${sets[@]}") || fail "sbatch failed: $first"
say "chain: first job $first (FIRN_WALL_MARGIN=$margin s: a budget of about $((59 - margin)) s)"
shown=0
while :; do
  ends=$(grep 'event=end' "$state" 2> /dev/null)
  n=0; [ -n "$ends" ] && n=$(grep -c . <<< "$ends")
  while [ "$shown" -lt "$n" ]; do
    shown=$((shown + 1))
    say "  $(sed -n "${shown}p" <<< "$ends")"
  done
  last=$(tail -n 1 <<< "$ends")
  if [ -n "$ends" ] && [[ $last != *action=resubmitted* ]] && [ -z "$(squeue -h -o %i)" ]; then break; fi
  [ "$(elapsed "$t0")" -lt "$timeout_s" ] || fail "the chain did not finish in $timeout_s s: $(squeue 2>&1)"
  sleep 1
done
t_chain=$(elapsed "$t0")
say "chain: $n jobs in $t_chain s; per job (jobcomp):"
grep -o 'JobId=[0-9]* .*' "$tmp/jobcomp.txt" | sed 's/^JobId=\([0-9]*\).* JobState=\([A-Z_]*\).* StartTime=\([^ ]*\) EndTime=\([^ ]*\).* ExitCode=\([^ ]*\).*/    job \1: \2, \3 .. \4, exit \5/'
for j in $(sed -n 's/^job=\([0-9]*\) .*event=end.*/\1/p' "$state"); do
  echo "  --- job $j:"; grep -v '^step ' "$tmp/job-$j.out" | sed 's/^/    /'
done
[[ $last == *action=finished* ]] || fail "the chain ended with: $last"
[ "$n" -ge 2 ] || fail "the chain needed only $n job (no resubmission was exercised): make the scene longer"
# Every job of the chain started where the previous one stopped, and advanced.
prev=-1
while read -r line; do
  s=$(sed -n 's/.* step=\(-\?[0-9]*\) .*/\1/p' <<< "$line")
  case $line in
    *event=start*) [ "$s" = "$prev" ] || fail "a job started at checkpoint step $s, not at the previous job's $prev: $line" ;;
    *event=end*action=finished*) ;;
    *event=end*) [ "$s" -gt "$prev" ] || fail "a job did not advance: $line"; prev=$s ;;
  esac
done < "$state"
for j in $(sed -n 's/^job=\([0-9]*\) .*event=start.*/\1/p' "$state" | tail -n +2); do
  grep -q 'continuing from the checkpoint at step' "$tmp/job-$j.out" || fail "job $j did not continue from a checkpoint"
done

# --- 4. the final frame --------------------------------------------------------------------
"$python" - "$tmp/reference" "$out" "$root/tests" <<'EOF' || fail "the chain's final frame differs from the uninterrupted run's"
import glob, os, sys
ref_dir, out_dir, tests = sys.argv[1:4]
sys.path.insert(0, tests)
import compare_frames as cf

def frames(d):
    return sorted(os.path.basename(p) for p in glob.glob(os.path.join(d, "particles_[0-9]*.h5")))

rf, cf_ = frames(ref_dir), frames(out_dir)
if not rf or not cf_:
    print("slurm_chain: no frames (reference %d, chain %d)" % (len(rf), len(cf_)))
    sys.exit(1)
report = cf.Report()
cf.compare_h5(report, "final frame", os.path.join(ref_dir, rf[-1]), os.path.join(out_dir, cf_[-1]), 0.0)
ok = report.identical and not report.problems
print("slurm_chain: final frame: reference %s, chain %s: %s (%d values)" % (
    rf[-1], cf_[-1], "bit-identical" if ok else "DIFFERENT", report.values))
for p in report.problems[:10]:
    print("    " + p)
if report.worst[1]:
    print("    worst element: " + report.worst[1])
# Reported, not required: the other frames and diagnostics.csv.
everything = cf.Report()
what = cf.compare_runs(everything, ref_dir, out_dir, 0.0)
print("slurm_chain: whole output (%s): %s" % (what, "bit-identical" if everything.identical and
      not everything.problems else "differs: " + "; ".join(everything.problems[:3] + [everything.worst[1]])))
sys.exit(0 if ok else 1)
EOF

say "PASS: Slurm's signal stopped firn at step $signal_step ($t_signal s); a chain of $n jobs ($t_chain s) ended with a final frame bit-identical to the uninterrupted run's ($t_ref s)"
