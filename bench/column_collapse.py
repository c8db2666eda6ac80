#!/usr/bin/env python3
"""Granular column collapse, resolved: runout and final height against aspect ratio.

    bench/column_collapse.py [--build build] [--aspect-ratios 0.5,1,3,6] [--refine 2]
                             [--ranks 2] [--out DIR] [--set KEY=VALUE]... [--no-nice] [--reuse]

The resolved version of the CI test tests/column_collapse.py (same scene, same measurement,
same published laws: Lube et al. 2005, Phys. Rev. E 72, 041301, with Lajeunesse et al. 2005,
Phys. Fluids 17, 103302, printed alongside; see that file's docstring for the definitions and
the reasons for the tolerances). Each aspect ratio a = H0/L0 is run on --ranks ranks with cells
of 5 mm / REFINE, with L0 = 0.2 m for a < 1, 0.1 m for 1 <= a < 2 and 0.05 m beyond, so that at
--refine 2 (the default) L0 is 80, 40 and 20 cells wide (twice the CI columns).

It prints one block per case (from the CI driver), then a table: runout (L_inf - L0)/L0 and
final height H_inf/L0 against both laws, the relative error against Lube's, whether the case is
inside the CI tolerance, the kinetic energy left, and the wall time; then the power-law exponent
of the runout between successive aspect ratios of the same regime (Lube: 1 for a < 1.8, 2/3 for
a > 2.8). The last line is machine-readable ("bench: column_collapse ...").

It is a measurement: exit 0 whatever the errors; 1 if a firn run failed.
Cost here (2 ranks, 2 shared cores, --refine 2, 0.5,1,3,6): see bench/README.md.
"""
import argparse
import math
import os
import sys
import tempfile
import time
import types

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
import column_collapse as cc  # noqa: E402


def l0_for(a):
    return 0.2 if a < 1 else (0.1 if a < 2 else 0.05)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default="build", help="build directory holding firn")
    ap.add_argument("--firn", default=None, help="the firn executable (default BUILD/firn)")
    ap.add_argument("--aspect-ratios", default="0.5,1,3,6")
    ap.add_argument("--refine", type=int, default=2, help="cells are 5 mm / REFINE")
    ap.add_argument("--ppc", type=int, default=cc.PPC, help=f"particles per cell, a square number ({cc.PPC})")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "firn-column-collapse"))
    ap.add_argument("--set", action="append", default=[], help="extra firn --set for every case")
    ap.add_argument("--min-thickness", type=float, default=0.0025, help="deposit threshold [m]")
    ap.add_argument("--no-nice", action="store_true", help="do not run firn under nice -n 5")
    ap.add_argument("--reuse", action="store_true",
                    help="evaluate the runs already in --out (same cases) instead of running them")
    args = ap.parse_args(argv)

    firn = args.firn or os.path.join(args.build, "firn")
    if not os.access(firn, os.X_OK):
        print(f"bench: no firn executable at {firn}")
        return 2
    dx = 0.005 / args.refine
    run_args = types.SimpleNamespace(
        firn=firn, ranks=args.ranks, set=args.set, timeout=7200, min_thickness=args.min_thickness,
        runout_tol=None, height_tol=None)
    # mpirun and its flags: $FIRN_MPIEXEC or the tests' default (tests/firn_run.py).
    wrapper = [] if args.no_nice else ["nice", "-n", "5"]
    os.makedirs(args.out, exist_ok=True)

    rows = []
    t_start = time.time()
    for a in [float(s) for s in args.aspect_ratios.split(",")]:
        cells = int(round(l0_for(a) / dx))
        case = cc.Case(a, cells, dx, args.ppc)
        if args.reuse:
            r = (os.path.join(args.out, f"a{case.a:g}_dx{case.dx:g}"), float("nan"))
        else:
            r = cc.run_case(run_args, case, args.out, wrapper)
        if r is None:
            print(f"bench: firn failed for {case.label()}")
            return 1
        res = cc.evaluate(run_args, case, r[0])
        res.update(wall=r[1], cells=cells, particles=case.cells_l0 * case.cells_h0 * case.ppc)
        rows.append(res)
    total = time.time() - t_start

    print()
    print(f"Granular column collapse, {args.ranks} ranks, dx = {dx:g} m, friction_angle from the scene"
          f" ({' '.join(args.set) or 'no --set'})")
    print("| a | regime | L0 cells | particles | runout | Lube | Lajeunesse | err (Lube) | height H/L0 | Lube | Lajeunesse"
          " | err (Lube) | in CI tol. | KE left | wall s |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        a = r["a"]
        law_r = r["law_r"]
        print(f"| {a:g} | {cc.regime(a)} | {r['cells']} | {r['particles']} | {r['runout']:.3f} | "
              f"{law_r if law_r else float('nan'):.3f} | {cc.lajeunesse_runout(a):.3f} | {r['err_r']:+.1%} | "
              f"{r['height']:.3f} | {r['law_h']:.3f} | {cc.lajeunesse_height(a):.3f} | {r['err_h']:+.1%} | "
              f"{'yes' if not r['problems'] else 'no'} | {r['ke']:.1e} | {r['wall']:.0f} |")
    print()
    for r0, r1 in zip(rows, rows[1:]):
        if cc.regime(r0["a"]) == cc.regime(r1["a"]) and r0["runout"] > 0 and r1["runout"] > 0:
            n = math.log(r1["runout"] / r0["runout"]) / math.log(r1["a"] / r0["a"])
            expect = 1.0 if r0["a"] < 1.8 else 2.0 / 3.0
            print(f"runout exponent between a = {r0['a']:g} and {r1['a']:g}: {n:.3f} (Lube: {expect:.3f})")
    worst_r = max(abs(r["err_r"]) for r in rows if r["law_r"])
    worst_h = max(abs(r["err_h"]) for r in rows)
    print(f"bench: column_collapse dx={dx:g} ranks={args.ranks} cases="
          + ",".join(f"{r['a']:g}:{r['runout']:.3f}:{r['height']:.3f}" for r in rows)
          + f" worst_runout_err={worst_r:.3f} worst_height_err={worst_h:.3f}"
          f" outside_ci_tol={sum(1 for r in rows if r['problems'])} wall_seconds={total:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
