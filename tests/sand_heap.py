#!/usr/bin/env python3
"""Sand heap: the deposit's slope angle against the Drucker-Prager friction angle.

    sand_heap.py FIRN SCENE WORKDIR [--ranks N] [--phi 20 35]
                 [--cell-size DX] [--set KEY=VALUE]... [--no-check]

Runs SCENE (inputs/sand_heap_floor.toml: a sand column 0.1 m wide and 0.2 m high collapsing on
a rough, sticky floor into a heap; the left wall, slip, is the heap's symmetry plane, so only
the right half is computed) once per friction angle phi, and measures the final slope angle of
the heap's flank.

The slope. The free surface h(x) is the highest particle in each column of width dx, plus dx/4
(the particles sit a quarter cell inside the material's edge). A straight line is fitted to
h(x) where 0.2 h_max <= h <= 0.8 h_max (away from the rounded top and the thin toe); the angle
is atan(-slope).

The reference. For a cohesionless Mohr-Coulomb material the steepest stable slope equals its
friction angle (infinite-slope stability; the angle of repose). Firn's Drucker-Prager cone
(Klar et al. 2016) is |dev tau| <= alpha (-tr tau) with alpha = sqrt(2/3) 2 sin(phi)/(3 -
sin(phi)), and in 2-D (plane strain, d = 2) this cone is exactly a Mohr-Coulomb criterion in
the plane, (s1 - s2)/2 <= sin(phi_2d) (-(s1 + s2)/2), with
    sin(phi_2d) = sqrt(2) alpha = (4/sqrt(3)) sin(phi) / (3 - sin(phi)),
so phi_2d = 17.3 deg for phi = 20, 27.5 for 30, 33.1 for 35, 45.4 for 45 (the 3-D triaxial
calibration seen in 2-D). The heap's angle of repose should be phi_2d, or a little below: MPM
deposits (Klar et al. 2016; column-collapse studies with MPM) come out a few degrees below the
friction angle, because the grains at the free surface carry no confinement, so they sit at the
cone's tip and slide, and the flow overshoots the static angle.

The deposit is formed quasi-statically: the scene damps the grid velocity (physics.damping =
10/s: terminal speed 1 m/s, a slow pour). Without damping the collapse of a column is a fast
flow that spreads the heap to a much lower slope (a run-out problem, not a repose one: Lube et
al. 2005; here 11.6 deg for phi = 35 without damping at dx = 5 mm, 18.9 with damping 3/s,
22.3 with 5/s, 28.2 with 10/s, 29.4 with 20/s).

When. The heap has formed by t = 0.75 s (mean speed below 5 mm/s); the scene ends at 1 s and
the angle is taken over 0.8 .. 1 s. Left longer, the heap keeps creeping: for phi = 35 the angle
falls to 24 deg by t = 3 s while the toe stays put and the surface sinks, the particles packing
denser than their J says (the area under the surface falls by 11 % while sum(V0 J) is unchanged;
Firn has no volume correction, Tampubolon et al. 2017). That is a solver limitation reported with
this test, not something it tolerates silently: the drift check below fails if it speeds up.

Checks (phi_2d as above, theta the measured angle):
  1. settled: the largest particle speed at the end < 0.05 m/s and theta changed by less than
     2 deg over the last 0.2 s (theta is the mean over the frames of that time);
  2. each theta within [phi_2d - 7, phi_2d + 2] deg. The low side: the coarse heap (dx = 5 mm,
     the heap about 17 cells high) measures 4-5 deg below phi_2d (28.0 for phi = 35, 13.0 for
     phi = 20); finer cells change that by less than 1 deg (28.6 and 13.9 at dx = 2.5 mm,
     bench/sand_heap.py), so it is the model's deficit, not the resolution's. The high side: a heap
     steeper than its material's repose angle would be a bug (friction or stiffness too high).
  3. theta grows with phi: theta(phi_max) - theta(phi_min) >= 0.6 (phi_2d(phi_max) -
     phi_2d(phi_min)) (15.8 deg between 20 and 35; measured 15.0).
The test fails if friction_angle is ignored (both heaps alike, 3.), if the yield surface is
too weak (a flatter heap, 2.) or if the heap does not come to rest (1.).
Exit status 0 pass, 1 fail.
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

LOW_TOL = 7.0       # deg below phi_2d
HIGH_TOL = 2.0      # deg above phi_2d
GROWTH = 0.6        # fraction of phi_2d's growth the measured angle must show
SPEED_TOL = 0.05    # m/s: settled
DRIFT_TOL = 2.0     # deg over the last DRIFT_TIME
DRIFT_TIME = 0.2    # s
BAND = (0.2, 0.8)   # fraction of the heap height fitted


def phi_2d(phi_deg):
    s = math.sin(math.radians(phi_deg))
    return math.degrees(math.asin(4 / math.sqrt(3) * s / (3 - s)))


def surface_angle(frame, dx):
    """(angle [deg], heap height [m], toe x [m]) of the flank in one frame."""
    x = frame["position"]
    col = np.floor(x[:, 0] / dx).astype(int)
    cols = np.unique(col)
    xc = (cols + 0.5) * dx
    h = np.array([x[col == c, 1].max() for c in cols]) + dx / 4
    hmax = h.max()
    band = (h >= BAND[0] * hmax) & (h <= BAND[1] * hmax)
    slope = np.polyfit(xc[band], h[band], 1)[0]
    return math.degrees(math.atan(-slope)), hmax, xc.max() + dx / 2


def run_firn(args, phi, out):
    cmd = firn_run.firn_command(args.firn, args.ranks, [
        args.scene, "--output", out,
        "--set", f"materials.sand.friction_angle={phi}",
        "--set", "output.progress_seconds=1000"])
    if args.cell_size:
        cmd += ["--set", f"domain.cell_size={args.cell_size}"]
    for s in args.set or []:
        cmd += ["--set", s]
    firn_run.run_or_exit(cmd, timeout=3600)


def measure(out, dx):
    """The angle averaged over the frames of the last DRIFT_TIME (the surface is rough at the
    particle scale: single frames scatter by about a degree), and its drift over that time."""
    frames = firn_frames.list_frames(out)
    t_end = frames[-1].time
    window = [r for r in frames if r.time >= t_end - DRIFT_TIME - 1e-9]
    angles = []
    for r in window:
        theta, hmax, toe = surface_angle(firn_frames.load_frame(r.path), dx)
        angles.append(theta)
    last = firn_frames.load_frame(frames[-1].path)
    speed = float(np.linalg.norm(last["velocity"], axis=1).max())
    return dict(theta=float(np.mean(angles)), drift=angles[-1] - angles[0], frames=len(angles), hmax=hmax,
                toe=toe, speed=speed, time=t_end)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("firn")
    ap.add_argument("scene")
    ap.add_argument("workdir")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--phi", type=float, nargs="+", default=[20.0, 35.0], help="friction angles [deg]")
    ap.add_argument("--cell-size", type=float, default=None, help="dx [m]; the scene's (5 mm) by default")
    ap.add_argument("--set", action="append", help="extra firn --set (e.g. to see the test fail)")
    ap.add_argument("--no-check", action="store_true", help="print the figures, always exit 0")
    args = ap.parse_args()

    if os.path.exists(args.workdir):
        shutil.rmtree(args.workdir)
    os.makedirs(args.workdir)
    results = []
    for phi in args.phi:
        out = os.path.join(args.workdir, f"phi{phi:g}")
        run_firn(args, phi, out)
        dx = args.cell_size or float(firn_frames_scene_dx(out))
        m = measure(out, dx)
        m.update(phi=phi, phi2d=phi_2d(phi), dx=dx)
        results.append(m)
        print(f"sand_heap: phi={phi:g} phi_2d={m['phi2d']:.1f} theta={m['theta']:.2f} "
              f"theta-phi_2d={m['theta'] - m['phi2d']:+.2f} theta-phi={m['theta'] - phi:+.2f} "
              f"height={m['hmax']:.4f} toe={m['toe']:.4f} dx={dx:g} t={m['time']:g} "
              f"max_speed={m['speed']:.4f} frames={m['frames']} drift_last_{DRIFT_TIME:g}s={m['drift']:+.2f}", flush=True)

    failures = []
    for m in results:
        if m["speed"] > SPEED_TOL or abs(m["drift"]) > DRIFT_TOL:
            failures.append(f"phi {m['phi']:g}: not settled (max speed {m['speed']:.3f} m/s, "
                            f"angle drift {m['drift']:+.2f} deg)")
        if not m["phi2d"] - LOW_TOL <= m["theta"] <= m["phi2d"] + HIGH_TOL:
            failures.append(f"phi {m['phi']:g}: slope {m['theta']:.2f} deg outside "
                            f"[{m['phi2d'] - LOW_TOL:.1f}, {m['phi2d'] + HIGH_TOL:.1f}]")
    if len(results) >= 2:
        lo = min(results, key=lambda m: m["phi"])
        hi = max(results, key=lambda m: m["phi"])
        need = GROWTH * (hi["phi2d"] - lo["phi2d"])
        grown = hi["theta"] - lo["theta"]
        print(f"sand_heap: growth theta({hi['phi']:g}) - theta({lo['phi']:g}) = {grown:.2f} deg "
              f"(phi_2d: {hi['phi2d'] - lo['phi2d']:.2f}, required >= {need:.2f})")
        if grown < need:
            failures.append(f"the slope does not grow with phi: {grown:.2f} deg < {need:.2f}")
    return firn_run.verdict(failures, args.no_check)


def firn_frames_scene_dx(out):
    """domain.cell_size of the scene that ran (out/scene.toml)."""
    import tomllib  # noqa: F401  (Python >= 3.11)
    with open(os.path.join(out, "scene.toml"), "rb") as f:
        return tomllib.load(f)["domain"]["cell_size"]


if __name__ == "__main__":
    sys.exit(main())
