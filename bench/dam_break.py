#!/usr/bin/env python3
"""Resolved dam break against Martin & Moyce (1952): the CI test's comparison at finer cells.

    bench/dam_break.py [--firn build/firn] [--ranks 2] [--cells 16 40] [--work DIR]

For each number of cells across the column a (dx = a / cells) it runs tests/dam_break.py (the
CTest validation_dam_break_np2 runs 16 cells) on inputs/dam_break.toml and prints its figures:
the fitted gate shift dT, the rms and worst |Z_sim(T - dT) - Z_exp(T)| over 1 <= T <= 3.33,
the same without the shift, and the front speed dZ/dT over T >= 1.4 against the experiment's.
See tests/dam_break.py for the reference data, the front definition and the tolerances. A
measurement, not a test: the pass/fail verdict of each resolution is printed, the exit status is
0 unless a run failed. 40 cells (12 800 particles, dx = 2.5 mm, the scene's own resolution) take
a few minutes on 2 ranks.
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.realpath(__file__))
ROOT = os.path.join(HERE, "..")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--firn", default=os.path.join(ROOT, "build", "firn"))
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--cells", type=int, nargs="+", default=[16, 40], help="cells across a = 0.1 m")
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "firn-bench-dam"))
    args = ap.parse_args()
    if not os.path.exists(args.firn):
        print("firn not found:", args.firn)
        return 2
    rows = []
    for cells in args.cells:
        dx = 0.1 / cells
        cmd = [sys.executable, os.path.join(ROOT, "tests", "dam_break.py"), args.firn,
               os.path.join(ROOT, "inputs", "dam_break.toml"), os.path.join(args.work, f"cells{cells}"),
               "--ranks", str(args.ranks), "--cell-size", repr(dx)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        print(p.stdout)
        m = re.search(r"^dam_break: .*$", p.stdout, re.M)
        if not m:
            print(p.stderr)
            return 1
        rows.append((cells, m.group(0), "PASS" if p.returncode == 0 else "FAIL"))
    print("summary (tolerances: 0.05 <= dT <= 0.35, rms <= 0.08, worst <= 0.15, speed within 10 %):")
    for cells, line, verdict in rows:
        print(f"  {verdict} cells={cells}: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
