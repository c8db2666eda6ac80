#!/bin/bash
# A parameter sweep: one Firn run per value of a scene key, each in its own output directory,
# and every run's `summary:` line collected into one CSV.
#
#   bash jobscripts/param_study.sh [VALUE...]
#   KEY=materials.water.bulk_modulus bash jobscripts/param_study.sh 1e5 2e5 4e5
#   # inside a Slurm allocation (salloc -n 8, or from a batch script):
#   LAUNCH="srun --mpi=pmix -n 8" bash jobscripts/param_study.sh
#
# Environment:
#   SCENE   scene file (default inputs/example.toml)
#   KEY     the scene key to vary (default materials.jelly.youngs_modulus); each VALUE is a
#           TOML value, given to firn as --set KEY=VALUE (strings need quotes: '"apic"')
#   OUT     parent output directory (default out/param_study); run i writes OUT/run_i
#   RANKS   MPI ranks per run (default 2), used by the default LAUNCH
#   LAUNCH  how to start a run (default "mpirun -n $RANKS")
#   FIRN    the executable (default build/firn)
#   EXTRA   more firn arguments for every run, split on spaces (e.g. "--set time.end=0.2")
# Result: OUT/summary.csv with columns
#   run,key,value,exit_status,steps,particles,stepping_seconds,particle_steps_per_second,output
# (the summary fields are empty for a run that failed). Each run's console output is in
# OUT/run_i.log, next to its output directory. Exits 1 if any run failed.
set -uo pipefail

scene=${SCENE:-inputs/example.toml}
key=${KEY:-materials.jelly.youngs_modulus}
out=${OUT:-out/param_study}
ranks=${RANKS:-2}
launch=${LAUNCH:-mpirun -n $ranks}
firn=${FIRN:-build/firn}
read -r -a extra <<< "${EXTRA:-}"
read -r -a launcher <<< "$launch"
values=("$@")
[ ${#values[@]} -gt 0 ] || values=(5e4 1e5 2e5 4e5)

# mpirun as root needs explicit permission (containers, CI); harmless otherwise.
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi

mkdir -p "$out"
csv=$out/summary.csv
echo "run,key,value,exit_status,steps,particles,stepping_seconds,particle_steps_per_second,output" > "$csv"
failed=0
for i in "${!values[@]}"; do
  value=${values[$i]}
  dir=$out/run_$i
  log=$out/run_$i.log
  echo "param_study: run $i: $key=$value -> $dir"
  "${launcher[@]}" "$firn" "$scene" --set "$key=$value" "${extra[@]}" --output "$dir" > "$log" 2>&1
  status=$?
  [ "$status" = 0 ] || { failed=1; echo "param_study: run $i failed (exit $status), see $log"; }
  # summary: steps=N particles=N stepping_seconds=S particle_steps_per_second=R  ->  N,N,S,R
  fields=$(sed -n 's/^summary: steps=\([^ ]*\) particles=\([^ ]*\) stepping_seconds=\([^ ]*\) particle_steps_per_second=\([^ ]*\)$/\1,\2,\3,\4/p' "$log" | tail -1)
  [ -n "$fields" ] || fields=",,,"
  # A value may contain commas (an array): quote it for the CSV.
  echo "$i,$key,\"${value//\"/\"\"}\",$status,$fields,$dir" >> "$csv"
done
echo "param_study: results in $csv"
cat "$csv"
exit "$failed"
