#!/usr/bin/env python3
"""Granular column collapse against the published 2-D (channel) scaling laws.

    column_collapse.py FIRN WORKDIR [--ranks 2] [--case A[:CELLS_L0[:DX]]]... [--set KEY=VALUE]...
                       [--runout-tol T] [--height-tol T] [--min-thickness 0.0025]

Reference (the law the test checks): Lube, Huppert, Sparks & Freundt 2005, "Collapses of
two-dimensional granular columns", Phys. Rev. E 72, 041301. Quasi-2-D channel experiments
(sand, rice, sugar, couscous; smooth and rough floors), a column of height H0 and width L0
against the closed end of a channel, released by lifting a gate; a = H0/L0:

    runout  (L_inf - L0)/L0 = 1.2 a          for a < 1.8
                            = 1.9 a^(2/3)    for a > 2.8
    height   H_inf / L0     = a              for a < 1.15     (the top of the column survives)
                            = a^(2/5)        for a > 1.15

Second opinion, printed next to it (not checked): Lajeunesse, Monnier & Homsy 2005, "Granular
slumping on a horizontal surface", Phys. Fluids 17, 103302 (glass beads in a channel):
runout 1.2 a for a < 2.3 and 1.9 a^(2/3) beyond (the same law, a different boundary),
height a for a < 0.7 and a^(1/3) beyond. At a = 6 the two height laws differ by 12 %, which
is the scatter between the experiments.

What is measured, from the last frame (firn's particles_NNNNNN.h5), with dx the cell size and
k = sqrt(particles per cell):
  * the deposit's thickness profile: particles counted in columns of width dx, thickness
    t(x) = count * (particle area) / dx (the initial particle area dx^2/ppc);
  * the runout front L_inf: scanning from the wall, the first column thinner than
    `--min-thickness` (default 2.5 mm, a few grain diameters; half a cell layer, one row of
    particles, at the CI cell size of 5 mm) ends the continuous deposit; L_inf = the largest
    particle x before it + dx/(2k) (the half particle spacing that makes the initial column
    measure exactly L0). A thin scatter of particles beyond a gap is not deposit. The
    threshold is a thickness in metres, not in cells, because the deposit ends in a tail
    thinner than a cell that lengthens with every refinement: at a = 0.5 (4 particles per
    cell) a half-cell threshold gives 0.708, 0.827, 0.935 at 5, 2.5 and 1.67 mm cells, 2.5 mm
    gives 0.708, 0.798, 0.793 (5 mm: 0.63, 0.70, 0.71);
  * the final height H_inf = the largest particle y of the continuous deposit + dx/(2k) (the
    summit: for a < 1.15 the untouched plateau, for tall columns the top near the wall);
  * that the pile has stopped: kinetic energy at the end < 1e-3 of the potential energy
    released (diagnostics.csv), and the front moved less than dx over the last 10 % of the run.
The same measurement on the first frame must return L0 and H0 (to 1e-9).

The material (tests/scenes/column_collapse_validation.toml): Drucker-Prager sand, rho 1600,
E 3.5e5 Pa (rho g H0 / E <= 1.3 %; ten times stiffer changes the a = 6 runout by +8 %),
nu 0.3, friction_angle 30 deg with the 2-D default cone, plane_strain, which is exactly the
Mohr-Coulomb criterion with phi_MC = friction_angle = 30 deg, the internal friction of the
experiments' sand and glass beads. (Before the `cone` key, Firn's 2-D cone was the triaxial one,
phi_MC = asin(sqrt(2) alpha(phi)), and this scene set friction_angle 32.3 to get phi_MC = 30.0.)
Rough floor: Coulomb friction tan(30 deg); smooth end wall (slip).

Particles per cell: 16 (4 x 4; `--ppc`). With 2 x 2 the tall column's deposit creeps down
after the front stops, as the sand heap does with 4 per cell (bench/README.md): at a = 6 (CI
size) the final height is 1.370, 1.568, 1.740, 1.779, 1.782 L0 with 4, 9, 16, 25, 36 per
cell, so 16 is converged to 2 % and 4 was 23 % low; the low column's height does not change.

Tolerances (relative to Lube's law; --runout-tol / --height-tol T replace them by +-T):
  * runout, a < 1.8: -15 % / +40 %; a > 2.8: -15 % / +45 %. Below: the experiments' scatter
    (the two groups' regime boundaries differ, 1.8 and 2.3, and their height laws by 12 % at
    a = 6). Above: plane strain has no side walls, whose friction shortens the channel flows
    (Balmforth & Kerswell 2005, J. Fluid Mech. 538, 399: the exponent grows from 0.65 in a
    narrow channel to 0.9 in a wide one; Firn with the friction of two walls 0.1 m apart put
    in by hand, 4 particles per cell: a = 6 runout +26 % -> -1 %, bench/README.md), and
    plane-strain DEM of glass beads (K. Kumar, PhD thesis, Cambridge 2015, ch. 4) gives 1.67 a
    and 2.5 a^(2/3), i.e. +39 % and +32 % on Lube. Firn at a = 6 with 16, 25, 36 particles
    per cell: +37 %, +32 %, +36 % (the chaotic flow's scatter between set-ups is a few per
    cent, hence +45 % for the tall column).
  * height, a < 1.8: +-5 %. The top of a low column does not move, so H_inf = H0 is sharp.
  * height, a > 2.8: -25 % / +15 %. Firn at the CI size: -15 %; with cells half as big
    (bench/column_collapse.py) -21 % (constant friction) and -18 % with mu(I) (-20 % and
    -19 % at 1.67 and 1.25 mm; the issue's target: within -20 %;
    `validation_column_collapse_a6_mu_i_np2` checks it at +-20 %).
The runout depends on the threshold, most at large a, where the tail is long and thin: at
the CI size a 5 mm threshold gives +15 % instead of +37 % at a = 6, +9 % instead of +13 % at
a = 0.5. 2.5 mm is the CI's half cell layer, the threshold chosen before the runs.
Both bands fail for a wrong material: with friction_angle 10 the sand runs into the far wall
(runout beyond +117 % at a = 0.5, +107 % at a = 6, heights -26 % and -65 %), and so it does on a
frictionless floor; friction_angle 20 gives runouts +66 % and beyond +107 % (16 per cell; with
4 per cell these were +118 %, +107 %, -34 %, -74 % and +97 %, +88 %).

Exit status 0 when every case is within the tolerances, 1 otherwise (or when a run fails).
It prints one line per case starting with "column_collapse:", machine-readable.
"""
import argparse
import math
import os
import shutil
import sys

import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import firn_frames  # noqa: E402
import firn_run  # noqa: E402

SCENE = os.path.join(HERE, "scenes", "column_collapse_validation.toml")
G = 9.81
PPC = 16  # particles per cell of the validation (see above: the deposit no longer changes with more)


# ---------------------------------------------------------------- the published laws
def lube_runout(a):
    """(L_inf - L0)/L0 of Lube et al. 2005; None in their transition 1.8 < a < 2.8."""
    if a < 1.8:
        return 1.2 * a
    if a > 2.8:
        return 1.9 * a ** (2.0 / 3.0)
    return None


def lube_height(a):
    """H_inf/L0 of Lube et al. 2005."""
    return a if a < 1.15 else a ** 0.4


def lajeunesse_runout(a):
    return 1.2 * a if a < 2.3 else 1.9 * a ** (2.0 / 3.0)


def lajeunesse_height(a):
    return a if a < 0.7 else a ** (1.0 / 3.0)


def default_tolerances(a):
    """((low, high) runout, (low, high) height) relative bands of the CI check; see above."""
    return ((-0.15, 0.40), (-0.05, 0.05)) if a < 1.8 else ((-0.15, 0.45), (-0.25, 0.15))


def regime(a):
    return "small a (linear)" if a < 1.8 else ("large a (a^2/3)" if a > 2.8 else "transition")


# ---------------------------------------------------------------- geometry of a case
class Case:
    """Aspect ratio a, cell size dx, L0 = cells_l0 * dx, H0 = a L0 (a whole number of cells)."""

    def __init__(self, a, cells_l0, dx, ppc=PPC):
        self.a = a
        self.dx = dx
        self.ppc = ppc
        self.k = int(round(math.sqrt(ppc)))
        self.cells_l0 = cells_l0
        self.cells_h0 = int(round(a * cells_l0))
        if abs(self.cells_h0 - a * cells_l0) > 1e-9:
            raise ValueError(f"a = {a} with {cells_l0} cells across L0 is not a whole number of cells")
        self.l0 = cells_l0 * dx
        self.h0 = self.cells_h0 * dx
        law = lube_runout(a) or lajeunesse_runout(a)
        # Room for twice the law's runout, so an overshoot is measured rather than walled in.
        self.cells_x = int(math.ceil(cells_l0 * (1 + 2.0 * law))) + 4
        self.cells_y = self.cells_h0 + 4
        # Flow time scale sqrt(H0/g): the front stops by 3-4 of it here (a = 0.5 and 6); the
        # run goes to 7 (the kinetic-energy and front checks below say whether that was enough).
        self.t_end = round(7.0 * math.sqrt(self.h0 / G), 3)

    def sets(self):
        ux, uy = self.cells_x * self.dx, self.cells_y * self.dx
        return [
            f"domain.cell_size={self.dx!r}",
            f"domain.upper=[{ux!r},{uy!r}]",
            f"bodies.0.upper=[{self.l0!r},{self.h0!r}]",
            f"bodies.0.particles_per_cell={self.ppc}",
            f"time.end={self.t_end!r}",
            f"output.interval={self.t_end / 10!r}",
        ]

    def label(self):
        return f"a={self.a:g} L0={self.l0:g} H0={self.h0:g} dx={self.dx:g} ({self.cells_l0}x{self.cells_h0} cells)"


# ---------------------------------------------------------------- measurement
def measure(position, dx, ppc, min_thickness=0.0025):
    """(L_inf, H_inf, thickness profile) of a deposit; see the module docstring."""
    x, y = position[:, 0], position[:, 1]
    k = int(round(math.sqrt(ppc)))
    half = dx / (2 * k)
    nbins = int(math.floor(x.max() / dx)) + 2
    idx = np.minimum((x / dx).astype(int), nbins - 1)
    counts = np.bincount(idx, minlength=nbins)
    thickness = counts * (dx * dx / ppc) / dx
    thin = np.nonzero(thickness < min_thickness)[0]
    end = thin[0] if thin.size else nbins  # first column that breaks the deposit
    inside = idx < end
    if not inside.any():
        return 0.0, 0.0, thickness
    return x[inside].max() + half, y[inside].max() + half, thickness


# ---------------------------------------------------------------- running firn
def run_case(args, case, workdir, wrapper=()):
    """Runs one case into WORKDIR/aA_dxDX; returns (output directory, wall seconds), or None if
    firn failed. `wrapper` goes before mpirun (bench/column_collapse.py runs it under nice)."""
    out = os.path.join(workdir, f"a{case.a:g}_dx{case.dx:g}")
    if os.path.exists(out):
        shutil.rmtree(out)
    firn_args = [SCENE, "--output", out]
    for s in case.sets() + args.set:
        firn_args += ["--set", s]
    cmd = list(wrapper) + firn_run.firn_command(args.firn, args.ranks, firn_args)
    p, wall = firn_run.run(cmd, args.timeout, env=firn_run.mpi_env(OMPI_MCA_mpi_yield_when_idle="1"))
    return (out, wall) if p.returncode == 0 else None


def evaluate(args, case, out):
    frames = firn_frames.list_frames(out)
    first = firn_frames.load_frame(frames[0].path)
    last = firn_frames.load_frame(frames[-1].path)
    prev = firn_frames.load_frame(frames[-2].path)
    diag = firn_frames.load_diagnostics(out)
    problems = []

    l_init, h_init, _ = measure(first["position"], case.dx, case.ppc, args.min_thickness)
    if abs(l_init - case.l0) > 1e-9 or abs(h_init - case.h0) > 1e-9:
        problems.append(f"the measurement of frame 0 gives L {l_init} H {h_init}, not L0 {case.l0} H0 {case.h0}")

    l_inf, h_inf, thickness = measure(last["position"], case.dx, case.ppc, args.min_thickness)
    l_prev, _, _ = measure(prev["position"], case.dx, case.ppc, args.min_thickness)
    runout = (l_inf - case.l0) / case.l0
    height = h_inf / case.l0
    far = (last["position"][:, 0].max() + case.dx / (2 * case.k) - case.l0) / case.l0

    released = diag["gravitational_energy"][0] - diag["gravitational_energy"][-1]
    ke_ratio = diag["kinetic_energy"][-1] / released if released > 0 else float("inf")
    if not ke_ratio < 1e-3:
        problems.append(f"not at rest: kinetic energy {ke_ratio:.2e} of the released potential energy (limit 1e-3)")
    if abs(l_inf - l_prev) > case.dx:
        problems.append(f"the front still moves: {l_prev:.4f} -> {l_inf:.4f} m over the last {last['time'] - prev['time']:.3g} s")
    if last["position"][:, 0].max() > case.cells_x * case.dx - 2 * case.dx:
        problems.append("the deposit reached the far wall")

    law_r, law_h = lube_runout(case.a), lube_height(case.a)
    tol_r, tol_h = default_tolerances(case.a)
    tol_r = (-args.runout_tol, args.runout_tol) if args.runout_tol is not None else tol_r
    tol_h = (-args.height_tol, args.height_tol) if args.height_tol is not None else tol_h
    band = lambda t: f"{t[0]:+.0%} .. {t[1]:+.0%}"  # noqa: E731
    err_r = runout / law_r - 1 if law_r else float("nan")
    err_h = height / law_h - 1
    if law_r is None:
        problems.append(f"a = {case.a} is in Lube's transition (1.8 < a < 2.8): no law to check")
    else:
        if not tol_r[0] <= err_r <= tol_r[1]:
            problems.append(f"runout {runout:.3f} is {err_r:+.1%} from Lube's {law_r:.3f} (allowed {band(tol_r)})")
    if not tol_h[0] <= err_h <= tol_h[1]:
        problems.append(f"final height {height:.3f} L0 is {err_h:+.1%} from Lube's {law_h:.3f} (allowed {band(tol_h)})")

    print(f"case {case.label()}, {regime(case.a)}, t_end {case.t_end} s ({len(frames)} frames)")
    print(f"  runout (L_inf-L0)/L0 = {runout:.3f}   Lube 2005 {law_r if law_r else float('nan'):.3f} ({err_r:+.1%},"
          f" allowed {band(tol_r)})"
          f"   Lajeunesse 2005 {lajeunesse_runout(case.a):.3f}   farthest particle {far:.3f}")
    print(f"  final height H_inf/L0 = {height:.3f}   Lube 2005 {law_h:.3f} ({err_h:+.1%}, allowed {band(tol_h)})"
          f"   Lajeunesse 2005 {lajeunesse_height(case.a):.3f}   (H_inf/H0 = {h_inf / case.h0:.3f})")
    print(f"  at rest: kinetic energy {ke_ratio:.1e} of the {released:.4g} J/m released;"
          f" front {l_prev:.4f} -> {l_inf:.4f} m over the last {last['time'] - prev['time']:.3g} s")
    prof = " ".join(f"{t / case.dx:.1f}" for t in thickness[: int(l_inf / case.dx) + 3])
    print(f"  thickness profile (cell layers per column of dx from the wall): {prof}")
    print(f"column_collapse: a={case.a:g} dx={case.dx:g} cells_L0={case.cells_l0} runout={runout:.4f} "
          f"runout_law={law_r if law_r else float('nan'):.4f} runout_err={err_r:+.4f} height={height:.4f} "
          f"height_law={law_h:.4f} height_err={err_h:+.4f} tol_runout={tol_r[0]:+.2f},{tol_r[1]:+.2f} "
          f"tol_height={tol_h[0]:+.2f},{tol_h[1]:+.2f} "
          f"ke_ratio={ke_ratio:.2e} "
          f"status={'FAIL' if problems else 'ok'}", flush=True)
    for msg in problems:
        print("  FAIL:", msg)
    return dict(a=case.a, dx=case.dx, runout=runout, law_r=law_r, err_r=err_r, height=height,
                law_h=law_h, err_h=err_h, ke=ke_ratio, far=far, problems=problems)


def parse_case(text, default_cells, default_dx, ppc):
    parts = text.split(":")
    a = float(parts[0])
    cells = int(parts[1]) if len(parts) > 1 and parts[1] else default_cells(a)
    dx = float(parts[2]) if len(parts) > 2 else default_dx
    return Case(a, cells, dx, ppc)


# CI sizes: both columns 5 mm cells; the low column 40 cells wide (20 high), the tall one
# 10 wide (60 high). 12 800 and 9 600 particles at 16 per cell.
def ci_cells(a):
    return 40 if a < 1 else 10


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("firn")
    ap.add_argument("workdir")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--case", action="append", default=[],
                    help="A[:CELLS_ACROSS_L0[:DX]]; default: 0.5 and 6 at the CI size")
    ap.add_argument("--dx", type=float, default=0.005)
    ap.add_argument("--ppc", type=int, default=PPC, help=f"particles per cell, a square number ({PPC})")
    ap.add_argument("--set", action="append", default=[], help="extra firn --set for every case")
    ap.add_argument("--min-thickness", type=float, default=0.0025, help="deposit threshold [m]")
    ap.add_argument("--runout-tol", type=float, default=None, help="default: by regime")
    ap.add_argument("--height-tol", type=float, default=None, help="default: by regime")
    ap.add_argument("--timeout", type=float, default=1800)
    args = ap.parse_args(argv)

    cases = [parse_case(c, ci_cells, args.dx, args.ppc) for c in (args.case or ["0.5", "6"])]
    os.makedirs(args.workdir, exist_ok=True)
    results = []
    for case in cases:
        r = run_case(args, case, args.workdir)
        if r is None:
            print(f"FAIL: firn failed for {case.label()}")
            return 1
        res = evaluate(args, case, r[0])
        res["wall"] = r[1]
        results.append(res)
    failed = [r for r in results if r["problems"]]
    print("column_collapse:", "PASS" if not failed else f"FAIL ({len(failed)} of {len(results)} cases)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
