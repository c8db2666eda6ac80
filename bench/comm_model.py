#!/usr/bin/env python3
"""The communication model: halo bytes against the subdomain surface, migration against crossings.

    bench/comm_model.py [--firn build/firn] [--scene inputs/snow_slab_large.toml]
                        [--cell-size 0.02] [--steps 200] [--velocity 3.46 -2.0 0.0]
                        [--grids 1x1x1 2x1x1 3x1x1 2x2x1 3x2x1 2x2x2] [--mpirun "..."]

Runs the scene (coarsened to --cell-size, output disabled, a fixed dt: the first CFL step of
the scene, so every rank count takes the same steps) for --steps steps on each process grid of
--grids (PETSc's -da_processors_x/y/z; oversubscribed: this counts, it does not time), its body 0
given --velocity (the snow slab's speed half-way down the slope, so that particles cross the
split from the first step), and reads the communication fields of the summary line (README,
"Console output"). Fits, through the origin, over the runs on more than one rank:

  halo bytes per step      H = alpha A   A: interface nodes, the node planes where two
                                            subdomains meet: sum over axes (p_d - 1) prod_{e!=d} N_e
  migration bytes per step M = beta  X   X: particles sent per step
  crossings per step       X = gamma A   (scene- and flow-dependent: the slab slides in +x),
                                         and per axis X = sum_d gamma_d A_d

and prints alpha against its ideal, 2 exchanges x 2 sides x ghost width x dof x 8 bytes (edges and
corners of the box stencil make it a little more), beta against the packed particle size. The last
line is machine-readable. A measurement, not a test: exit 0 unless a run failed (then 1).
"""
import argparse
import os
import re
import shlex
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
ROOT = os.path.join(HERE, "..")

MPIRUN = "mpirun --allow-run-as-root --oversubscribe --bind-to none"


def summary_fields(text):
    line = next((l for l in text.splitlines() if l.startswith("summary:")), None)
    if line is None:
        return None
    return {k: float(v) for k, v in (kv.split("=", 1) for kv in line.split()[1:])}


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    print("$", shlex.join(cmd), "->", p.returncode, flush=True)
    if p.returncode != 0:
        print(p.stdout[-3000:], p.stderr[-3000:])
        sys.exit(1)
    return p.stdout


def fit_through_origin(x, y):
    """y = c x by least squares; c and the largest relative residual."""
    c = sum(a * b for a, b in zip(x, y)) / sum(a * a for a in x)
    worst = max(abs(b - c * a) / (c * a) for a, b in zip(x, y)) if c else float("nan")
    return c, worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--firn", default=os.path.join(ROOT, "build", "firn"))
    ap.add_argument("--scene", default=os.path.join(ROOT, "inputs", "snow_slab_large.toml"))
    ap.add_argument("--cell-size", type=float, default=0.02)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--velocity", type=float, nargs="+", default=[3.46, -2.0, 0.0])
    ap.add_argument("--grids", nargs="+", default=["1x1x1", "2x1x1", "3x1x1", "2x2x1", "3x2x1", "2x2x2"])
    ap.add_argument("--mpirun", default=MPIRUN)
    args = ap.parse_args()

    sets = ["domain.cell_size=%g" % args.cell_size, "output.enabled=false", "domain.rebalance_interval=0",
            "bodies.0.velocity=[%s]" % ", ".join("%g" % v for v in args.velocity)]
    check = run([args.firn, args.scene, "--check"] + sum((["--set", s] for s in sets), []))
    nodes = [int(n) for n in re.search(r"^grid ([\d x]+) nodes", check, re.M).group(1).split(" x ")]
    dt = float(re.search(r"^first dt (\S+)", check, re.M).group(1))
    dim = len(nodes)
    sets += ["time.dt=%.17g" % dt, "time.end=%.17g" % (args.steps * dt)]

    rows = []
    for spec in args.grids:
        procs = [int(p) for p in spec.split("x")][:dim]
        ranks = 1
        for p in procs:
            ranks *= p
        options = sum((["-da_processors_" + "xyz"[d], str(p)] for d, p in enumerate(procs)), [])
        cmd = shlex.split(args.mpirun) + ["-n", str(ranks), args.firn, args.scene] + \
            sum((["--set", s] for s in sets), []) + options
        f = summary_fields(run(cmd))
        if f is None or "halo_bytes_per_step" not in f:
            print("no communication fields in the summary line")
            return 1
        # Interface nodes per axis: p_d - 1 planes of the nodes across that axis.
        areas = []
        for d in range(dim):
            plane = 1
            for e in range(dim):
                if e != d:
                    plane *= nodes[e]
            areas.append((procs[d] - 1) * plane)
        area = sum(areas)
        steps = f["steps"]
        rows.append({
            "grid": spec, "ranks": ranks, "area": area, "areas": areas, "steps": steps, "seconds": f["stepping_seconds"],
            "halo": f["halo_bytes_per_step"], "halo_max": f["halo_bytes_per_step_max"],
            "halo_messages": (f["halo_p2g_messages"] + f["halo_g2p_messages"]) / steps,
            "moved": f["migrate_particles"] / steps, "moved_max": f["migrate_particles_max"] / steps,
            "migrate": f["migrate_bytes_per_step"], "migrate_messages": f["migrate_messages"] / steps,
            "particles": f["particles"],
        })

    print("\nscene %s, cell size %g m, grid %s nodes, %d steps of dt %.4g s, body 0 at %s m/s"
          % (os.path.basename(args.scene), args.cell_size, " x ".join(map(str, nodes)), args.steps, dt, args.velocity))
    print("%-6s %5s %8s %12s %12s %8s %10s %10s %12s %9s" % (
        "grid", "ranks", "A nodes", "halo B/step", "max rank", "msgs", "sent/step", "max rank", "migr B/step",
        "step s"))
    for r in rows:
        print("%-6s %5d %8d %12.4g %12.4g %8.1f %10.1f %10.1f %12.4g %9.4f" % (
            r["grid"], r["ranks"], r["area"], r["halo"], r["halo_max"], r["halo_messages"], r["moved"],
            r["moved_max"], r["migrate"], r["seconds"] / r["steps"]))
    split = [r for r in rows if r["ranks"] > 1]
    if not split:
        print("comm_model: no run on more than one rank")
        return 1
    alpha, alpha_err = fit_through_origin([r["area"] for r in split], [r["halo"] for r in split])
    moving = [r for r in split if r["moved"] > 0]
    beta, beta_err = fit_through_origin([r["moved"] for r in moving], [r["migrate"] for r in moving]) \
        if moving else (float("nan"), float("nan"))
    gamma, gamma_err = fit_through_origin([r["area"] for r in split], [r["moved"] for r in split])
    # Crossings per axis: the flow crosses the planes across its direction only, so
    # X = sum_d gamma_d A_d (least squares over the runs; an axis without a cut stays unknown).
    cut = [d for d in range(dim) if any(r["areas"][d] for r in split)]
    gamma_d = [float("nan")] * dim
    if cut:
        solution = np.linalg.lstsq(np.array([[r["areas"][d] for d in cut] for r in split], float),
                                   np.array([r["moved"] for r in split], float), rcond=None)[0]
        for d, g in zip(cut, solution):
            gamma_d[d] = g
    dof = dim + 1  # mass and momentum (MLS/APIC/PIC; FLIP has dim more)
    print("\nhalo:      H = %.4g bytes per interface node per step (largest relative residual %.3f); "
          "ideal 2 x 2 x 1 x %d x 8 = %d for the quadratic kernel" % (alpha, alpha_err, dof, 32 * dof))
    print("migration: M = %.4g bytes per particle sent (residual %.2g); crossings X = %.4g per interface node per "
          "step (largest relative residual %.3f)" % (beta, beta_err, gamma, gamma_err))
    print("           per axis: X = %s" % " + ".join("%.4g A_%s" % (g, "xyz"[d]) for d, g in enumerate(gamma_d)))
    print("comm_model: scene=%s cell_size=%g steps=%d dt=%.6g grids=%s halo_bytes_per_interface_node=%.6g "
          "halo_fit_max_rel_residual=%.4f halo_ideal=%d migrate_bytes_per_particle=%.6g "
          "crossings_per_interface_node_per_step=%.6g crossings_fit_max_rel_residual=%.4f %s failed=none"
          % (os.path.basename(args.scene), args.cell_size, args.steps, dt, ",".join(args.grids), alpha, alpha_err,
             32 * dof, beta, gamma, gamma_err,
             " ".join("crossings_per_%s_node_per_step=%.6g" % ("xyz"[d], g) for d, g in enumerate(gamma_d))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
