#!/usr/bin/env python3
"""domain.rebalance_interval: the particle imbalance over time and the wall time per step.

    bench/rebalance.py [--firn build/firn] [--scene inputs/snow_slab_large.toml]
                       [--cell-size 0.02] [--ranks 2] [--intervals 0 50 200] [--every 100]
                       [--end 1.0] [--work DIR] [--mpirun "..."]

Runs the scene (coarsened to --cell-size, until --end, a frame every quarter of it, a
diagnostics.csv row every --every steps) once per rebalance interval on --ranks ranks, and
prints for each: the imbalance (largest particle count on a rank over the mean: diagnostics.csv's
`imbalance`) at a few times and its particle-step average (the wall time a step costs follows
the largest rank), the wall time per step over each quarter of the run (from the rows'
`wall_seconds`, stepping only) and overall (the summary line's stepping_seconds / steps), and what
the rebalances moved (the summary line's rebalance_particles and rebalance_bytes). The last line
is machine-readable. A measurement, not a test: exit 0 unless a run failed (then 1).
"""
import argparse
import csv
import os
import shlex
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.realpath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, HERE)
from comm_model import MPIRUN, summary_fields  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--firn", default=os.path.join(ROOT, "build", "firn"))
    ap.add_argument("--scene", default=os.path.join(ROOT, "inputs", "snow_slab_large.toml"))
    ap.add_argument("--cell-size", type=float, default=0.02)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--intervals", type=int, nargs="+", default=[0, 50, 200])
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--work", default=None)
    ap.add_argument("--mpirun", default=MPIRUN)
    args = ap.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="firn-rebalance-")

    results = []
    for interval in args.intervals:
        out = os.path.join(work, "interval_%d_np%d" % (interval, args.ranks))
        sets = ["domain.cell_size=%g" % args.cell_size, "domain.rebalance_interval=%d" % interval,
                "time.end=%g" % args.end, "output.interval=%g" % (args.end / 4),
                "output.diagnostics_interval=%d" % args.every, "output.progress_seconds=1e9"]
        cmd = shlex.split(args.mpirun) + ["-n", str(args.ranks), args.firn, args.scene, "--output", out] + \
            sum((["--set", s] for s in sets), [])
        p = subprocess.run(cmd, capture_output=True, text=True)
        print("$", shlex.join(cmd), "->", p.returncode, flush=True)
        with open(os.path.join(work, "interval_%d_np%d.stdout" % (interval, args.ranks)), "w") as fh:
            fh.write(p.stdout)
        f = summary_fields(p.stdout)
        if p.returncode != 0 or f is None:
            print(p.stdout[-3000:], p.stderr[-3000:])
            return 1
        with open(os.path.join(out, "diagnostics.csv")) as fh:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        # Particle-step average of the imbalance between rows (each row stands for the steps
        # since the previous one).
        weighted = sum(r["imbalance"] * (r["step"] - q["step"]) for q, r in zip(rows, rows[1:]))
        average = weighted / (rows[-1]["step"] - rows[0]["step"])
        quarters = []
        for k in range(4):
            t0, t1 = args.end * k / 4, args.end * (k + 1) / 4
            inside = [r for r in rows if t0 - 1e-12 <= r["time"] <= t1 + 1e-12]
            a, b = inside[0], inside[-1]
            quarters.append((b["wall_seconds"] - a["wall_seconds"]) / max(1.0, b["step"] - a["step"]))
        samples = {}
        for t in (0.0, 0.25, 0.5, 0.75, 1.0):
            samples[t] = min(rows, key=lambda r: abs(r["time"] - t * args.end))["imbalance"]
        results.append({"interval": interval, "steps": f["steps"], "per_step": f["stepping_seconds"] / f["steps"],
                        "average": average, "max": max(r["imbalance"] for r in rows), "samples": samples,
                        "quarters": quarters, "moved": f["rebalance_particles"], "bytes": f["rebalance_bytes"],
                        "particles": f["particles"]})

    print("\nscene %s, cell size %g m, %d ranks, to t = %g s (%d particles)"
          % (os.path.basename(args.scene), args.cell_size, args.ranks, args.end, results[0]["particles"]))
    print("%-9s %6s %8s %8s %6s  %-34s %-34s %10s %10s" % (
        "interval", "steps", "s/step", "imb avg", "max", "imbalance at t/end = 0 .25 .5 .75 1",
        "s/step per quarter of the run", "moved", "MB moved"))
    for r in results:
        print("%-9d %6d %8.4f %8.3f %6.3f  %-34s %-34s %10d %10.1f" % (
            r["interval"], r["steps"], r["per_step"], r["average"], r["max"],
            " ".join("%.3f" % r["samples"][t] for t in sorted(r["samples"])),
            " ".join("%.4f" % q for q in r["quarters"]), r["moved"], r["bytes"] / 1e6))
    print("rebalance: scene=%s cell_size=%g ranks=%d %s failed=none" % (
        os.path.basename(args.scene), args.cell_size, args.ranks,
        " ".join("interval%d_s_per_step=%.5f interval%d_imbalance_avg=%.4f interval%d_imbalance_max=%.4f"
                 % (r["interval"], r["per_step"], r["interval"], r["average"], r["interval"], r["max"])
                 for r in results)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
