#!/usr/bin/env python3
"""Dam break: the surge front against Martin & Moyce (1952), n^2 = 2.

    dam_break.py FIRN SCENE WORKDIR [--ranks N] [--cell-size DX] [--set KEY=VALUE]...
                 [--no-check] [--quiet]

Runs SCENE (inputs/dam_break.toml: a water column a = 0.1 m wide and 2a high against the left
wall of a 0.6 m long tank, slip walls) under mpirun, extracts the surge front at every frame and
compares it with the experiment.

Reference: J. C. Martin and W. J. Moyce, "Part IV. An experimental study of the collapse of
liquid columns on a rigid horizontal plane", Phil. Trans. R. Soc. Lond. A 244 (1952) 312-324,
Table 2: n^2 = 2 (height 2a), a = 2.25 in. Dimensionless front Z = x/a against
T = t sqrt(2 g / a). The points below are that table as transcribed in Ocellaris
(TormodLandet/Ocellaris, "Data from Martin and Moyce (1952), Table 2 and 6") and, to T = 2.96
with two-digit rounding differences (1.82/1.83, 1.97/1.98, 1.23/1.22), in Lethe
(chaos-polymtl/lethe, examples/multiphysics/dam-break/dam-break-2d.py); Koshizuka & Oka (1996,
Nucl. Sci. Eng. 123, Fig. 5) compare with the same data.

The front. Particles sit on a lattice of spacing dx/2 (4 per cell), the outermost a quarter
cell inside the material's edge, so the front is x_front = x_k + dx/4 (Z = 1 at T = 0), where
x_k is the k-th largest x among the particles in the floor layer y < a/2, k = 3: one or two
stray particles thrown ahead do not move it (the largest x is printed too).

The gate. The experiment is known to lag the ideal-fluid collapse at the start: the column was
released by removing a gate (Martin & Moyce: a paper diaphragm), which takes a finite time and
holds the column back, and the front of a real liquid is retarded by surface tension and the
floor's no-slip layer. Simulations of this test therefore run ahead of the data by a time shift
that is nearly constant once the surge is established (Lethe shifts its curves by 0.175 in T;
SPH and MPS papers show the same offset). This test handles it explicitly: it fits one shift
dT (simulation time later = experiment time, i.e. Z_sim(T - dT) against Z_exp(T)) by least
squares over the points with 1.0 <= T <= T_max, and checks

  1. the shift is a plausible gate delay: 0.05 <= dT <= 0.35 (an ideal fluid must run ahead of
     the experiment, never behind it; a fluid that does not is too slow or too viscous);
  2. the shifted curve matches the data: rms |Z_sim(T - dT) - Z_exp(T)| <= 0.08 and the worst
     point <= 0.15 (Z in units of a; the table's own resolution is 0.11 in Z, the spacing of
     the 1/4-inch marks read at a = 2.25 in, and about 0.05 in T);
  3. the front speed dZ/dT over T = 1.4 .. T_max (a straight-line fit; the surge runs at a
     nearly constant speed there, set by gravity and the column height, not by the gate)
     is within 10 % of the data's.

T_max = 3.33 (the table's last point) or earlier if the front reaches 0.9 of the tank.
Points before T = 1.0 are printed but not scored: there the gate dominates.

Why these tolerances: with the shift taken out, the coarse CI run (dx = a/16) and the resolved
run (dx = a/40, bench/dam_break.py) both stay within about 0.05 rms of the table; a wrong
gravity (g/2: T is then off by sqrt(2)) or a much too viscous fluid (eta = 5 Pa s, Re ~ 20)
moves the front by several tenths of a and breaks 2. or 3. (run with --set to see it fail).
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

# Martin & Moyce (1952), Table 2, n^2 = 2, a = 2.25 in: T = t sqrt(2g/a), Z = x/a.
MM_T = np.array([0.41, 0.84, 1.19, 1.43, 1.63, 1.83, 1.98, 2.20, 2.32, 2.51, 2.65, 2.83, 2.98, 3.11, 3.33])
MM_Z = np.array([1.11, 1.22, 1.44, 1.67, 1.89, 2.11, 2.33, 2.56, 2.78, 3.00, 3.22, 3.44, 3.67, 3.89, 4.11])

A = 0.1            # column width [m] (inputs/dam_break.toml)
G = 9.81           # the scene's gravity [m/s^2], used for T = t sqrt(2g/a)
T_SCORE = 1.0      # points before this are the gate's, not scored
T_SPEED = 1.4      # the speed fit starts here
SHIFT_MIN = 0.05
SHIFT_MAX = 0.35
RMS_TOL = 0.08
WORST_TOL = 0.15
SPEED_TOL = 0.10
K_STRAY = 3


def run_firn(args, out):
    cmd = firn_run.firn_command(args.firn, args.ranks, [
        args.scene, "--output", out,
        "--set", f"domain.cell_size={args.cell_size}",
        "--set", f"time.end={args.end}",
        "--set", f"output.interval={args.interval}",
        "--set", "output.progress_seconds=1000"])
    for s in args.set or []:
        cmd += ["--set", s]
    firn_run.run_or_exit(cmd, timeout=1800)


def fronts(out, dx):
    """(T, Z, Z of the single largest x) per frame."""
    scale = math.sqrt(2 * G / A)
    rows = []
    for ref in firn_frames.list_frames(out):
        f = firn_frames.load_frame(ref.path)
        x = f["position"]
        floor = np.sort(x[x[:, 1] < 0.5 * A, 0])
        if floor.size < K_STRAY:
            continue
        rows.append((f["time"] * scale, (floor[-K_STRAY] + dx / 4) / A, (floor[-1] + dx / 4) / A))
    return np.array(rows)


def compare(sim, t_max):
    """Fit the gate shift, return a dict of the figures."""
    ts, zs = sim[:, 0], sim[:, 1]
    use = (MM_T >= T_SCORE) & (MM_T <= t_max)
    te, ze = MM_T[use], MM_Z[use]

    def resid(shift):
        return np.interp(te - shift, ts, zs) - ze

    shifts = np.arange(-0.6, 0.8001, 0.0025)
    cost = [np.sum(resid(s) ** 2) for s in shifts]
    shift = float(shifts[int(np.argmin(cost))])
    r = resid(shift)
    r0 = resid(0.0)
    sp = (MM_T >= T_SPEED) & (MM_T <= t_max)
    speed_exp = np.polyfit(MM_T[sp], MM_Z[sp], 1)[0]
    ws = (ts >= T_SPEED) & (ts <= t_max)
    speed_sim = np.polyfit(ts[ws], zs[ws], 1)[0]
    return dict(shift=shift, rms=float(np.sqrt(np.mean(r ** 2))), worst=float(np.max(np.abs(r))),
                rms0=float(np.sqrt(np.mean(r0 ** 2))), worst0=float(np.max(np.abs(r0))),
                speed_sim=float(speed_sim), speed_exp=float(speed_exp), n=int(use.sum()), t_max=t_max)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("firn")
    ap.add_argument("scene")
    ap.add_argument("workdir")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--cell-size", type=float, default=0.00625, help="dx [m]; a/16 by default")
    ap.add_argument("--end", type=float, default=0.24, help="time.end [s] (T = 3.36)")
    ap.add_argument("--interval", type=float, default=0.005)
    ap.add_argument("--set", action="append", help="extra firn --set (e.g. to see the test fail)")
    ap.add_argument("--no-check", action="store_true", help="print the figures, always exit 0")
    args = ap.parse_args()

    if os.path.exists(args.workdir):
        shutil.rmtree(args.workdir)
    os.makedirs(args.workdir)
    out = os.path.join(args.workdir, "out")
    run_firn(args, out)
    sim = fronts(out, args.cell_size)
    # The front must not be near the far wall (x = 0.6 m, Z = 6) in the scored range.
    hit = sim[sim[:, 1] >= 0.9 * 6.0]
    t_max = min(MM_T[-1], hit[0, 0] if len(hit) else np.inf)

    print("    T    Z_sim  Z_max   (Z_exp at the table's T)")
    for t, z, zmax in sim:
        print(f"  {t:5.2f}  {z:5.3f}  {zmax:5.3f}")
    c = compare(sim, t_max)
    print("  table: T     Z_exp  Z_sim(T)  Z_sim(T - dT)")
    for te, ze in zip(MM_T, MM_Z):
        if te <= t_max:
            print(f"        {te:4.2f}  {ze:5.2f}  {np.interp(te, sim[:, 0], sim[:, 1]):6.3f}  "
                  f"{np.interp(te - c['shift'], sim[:, 0], sim[:, 1]):6.3f}{'' if te >= T_SCORE else '  (gate, not scored)'}")
    print(f"dam_break: dx={args.cell_size} cells_per_a={A / args.cell_size:.0f} points={c['n']} "
          f"T_max={c['t_max']:.2f} shift_dT={c['shift']:.3f} rms={c['rms']:.3f} worst={c['worst']:.3f} "
          f"rms_unshifted={c['rms0']:.3f} worst_unshifted={c['worst0']:.3f} "
          f"speed_sim={c['speed_sim']:.3f} speed_exp={c['speed_exp']:.3f} "
          f"speed_ratio={c['speed_sim'] / c['speed_exp']:.3f}")

    failures = []
    if not SHIFT_MIN <= c["shift"] <= SHIFT_MAX:
        failures.append(f"gate shift dT = {c['shift']:.3f} outside [{SHIFT_MIN}, {SHIFT_MAX}]")
    if c["rms"] > RMS_TOL:
        failures.append(f"rms front error {c['rms']:.3f} a > {RMS_TOL} a")
    if c["worst"] > WORST_TOL:
        failures.append(f"worst front error {c['worst']:.3f} a > {WORST_TOL} a")
    if abs(c["speed_sim"] / c["speed_exp"] - 1) > SPEED_TOL:
        failures.append(f"front speed {c['speed_sim']:.3f} against {c['speed_exp']:.3f} (> {SPEED_TOL:.0%} off)")
    return firn_run.verdict(failures, args.no_check)


if __name__ == "__main__":
    sys.exit(main())
