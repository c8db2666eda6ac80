#!/usr/bin/env python3
"""End-to-end checks of the implicit integrator (time.integrator = "implicit") through the firn
command under mpirun.

    implicit_cli.py CHECK FIRN WORKDIR [--ranks N]

CHECK is one of:
  retry_stop       Newton cannot converge: exit status 2, one message naming the step, the time,
                   the halved dt and the residual; what was written before stays readable
  retry_succeed    Newton fails at dt_max on the impact steps but converges at dt/2: exit 0,
                   diagnostics.csv counts the retries and shows the halved steps
  petsc_options    -implicit_snes_monitor, -implicit_ksp_converged_reason, -log_view and
                   -implicit_ksp_type minres
  snowball         snow at 10x the explicit run's dt against the explicit run: conservation and
                   the distribution of Jp
  column_collapse  sand at 10x the explicit run's dt against the explicit run: conservation,
                   runout and final height (the sand flows inside the solve)
The scenes: tests/scenes/implicit_block_2d.toml (a stiff block dropped on a sticky floor; see its
header for the iteration counts), inputs/snowball.toml at 1 cm cells, and the CI-sized a = 0.5
case of tests/column_collapse.py. Every tolerance is stated, with what was measured, at the check.

Exit status 0 when every check of CHECK passes, 1 otherwise; each failure is printed.
"""
import argparse
import math
import os
import re
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import column_collapse  # noqa: E402
import firn_frames  # noqa: E402
import firn_run  # noqa: E402

BLOCK = os.path.join(HERE, "scenes", "implicit_block_2d.toml")
SNOWBALL = os.path.join(HERE, "..", "inputs", "snowball.toml")
DT_MAX = 1e-3  # time.dt_max of BLOCK
EVENTS = ("FirnImplicitSolve", "FirnImplicitResidual", "FirnImplicitHessian", "FirnImplicitPCSetUp",
          "FirnImplicitEnergy")
# The stop message of src/implicit.cpp (ImplicitIntegrator::update_grid).
NUMBER = r"([0-9.eE+-]+)"
STOP = re.compile(rf"firn: run stopped: step (\d+), time {NUMBER} s: the implicit solve did not converge at dt "
                  rf"{NUMBER} s after (\d+) halving\(s\) of the step \((\w+) after (\d+) Newton iteration\(s\); "
                  rf"residual {NUMBER} kg m/s, tolerance {NUMBER} kg m/s\)")
IMPLICIT = 'time.integrator="implicit"'


def firn(args, scene, out, sets=(), options=()):
    """Runs firn on args.ranks ranks; returns the CompletedProcess. Open MPI yields the core
    while it waits: the Krylov iterations synchronise the ranks several times each, and a
    busy-polling rank that shares a core with the other slows every solve by 5-15x."""
    cmd = [scene, "--output", out]
    for s in sets:
        cmd += ["--set", s]
    p, _ = firn_run.run(firn_run.firn_command(args.firn, args.ranks, cmd + list(options)), timeout=600,
                        env=firn_run.mpi_env(OMPI_MCA_mpi_yield_when_idle="1"))
    return p


def by_id(frame, name):
    """frame[name] in the order of the particle ids."""
    return frame[name][np.argsort(frame["id"])]


def check_conserved(out, failures, reference=None):
    """The frames of OUT pass check_output.py, and the last has the first frame's particles (the
    same ids, each once) and total mass; so has REFERENCE (another run's first frame), if given.
    Returns the last frame."""
    c = subprocess.run([sys.executable, os.path.join(HERE, "check_output.py"), out], capture_output=True, text=True)
    if c.returncode != 0:
        failures.append(f"check_output.py rejected {out}: {c.stdout}{c.stderr}")
    frames = firn_frames.list_frames(out)
    first, last = firn_frames.load_frame(frames[0].path), firn_frames.load_frame(frames[-1].path)
    for f, what in ((last, f"the last frame of {out}"), (reference, "the explicit run")):
        if f is None:
            continue
        if len(f["id"]) != len(first["id"]) or not np.array_equal(np.sort(f["id"]), np.sort(first["id"])):
            failures.append(f"{what}: {len(f['id'])} particles, not the {len(first['id'])} ids of frame 0")
        if not np.isclose(f["mass"].sum(), first["mass"].sum(), rtol=1e-12, atol=0):
            failures.append(f"{what}: total mass {f['mass'].sum()!r}, frame 0 {first['mass'].sum()!r}")
    d = firn_frames.load_diagnostics(out)
    if not np.allclose(d["mass"], d["mass"][0], rtol=1e-12, atol=0) or (d["particles"] != len(first["id"])).any():
        failures.append(f"{out}/diagnostics.csv: particles or mass not constant")
    return last


# ---------------------------------------------------------------- 1. retries
def check_retry_stop(args, work, failures):
    # One Newton iteration cannot reach 1e-12 of the momentum scale once the block touches the
    # floor (step 7; the free-fall steps converge with none: the predictor has no strain), nor at
    # dt/2 or dt/4. Frames every 2 ms: the last is step 6, the step before the failing one.
    out = os.path.join(work, "out")
    p = firn(args, BLOCK, out, ["implicit.max_newton=1", "implicit.tolerance=1e-12", "implicit.max_retries=2",
                                "output.interval=0.002"])
    if p.returncode != 2:
        failures.append(f"exit status {p.returncode}, expected 2 (the run stopped)")
    found = STOP.findall(p.stderr)
    if len(found) != 1:
        failures.append(f"the stop message appears {len(found)} times in stderr, expected once: {p.stderr[-2000:]}")
        return
    step, time, dt, halvings, reason, newton, residual, tolerance = found[0]
    step, time, dt, residual, tolerance = int(step), float(time), float(dt), float(residual), float(tolerance)
    print(f"stopped at step {step}, t {time} s, dt {dt} s, {halvings} halvings, {reason}, residual {residual:.3e} "
          f"tolerance {tolerance:.3e} kg m/s")
    if int(halvings) != 2 or not math.isclose(dt, DT_MAX / 4, rel_tol=5e-3):  # dt printed with 3 digits
        failures.append(f"{halvings} halvings to dt {dt}, expected 2 to dt_max/4 = {DT_MAX / 4}")
    if reason != "DIVERGED_MAX_IT" or int(newton) != 1:
        failures.append(f"reason {reason} after {newton} iterations, expected DIVERGED_MAX_IT after 1")
    if not 0 < tolerance < residual:
        failures.append(f"residual {residual} is not above the tolerance {tolerance} > 0")
    if step < 2:
        failures.append(f"the run stopped at step {step}, before any step succeeded")
        return
    # What stays: every frame written before, readable; diagnostics.csv to the step before the
    # failing one (whose row, with its halvings, is never written: they are in the message only).
    last = check_conserved(out, failures)
    d = firn_frames.load_diagnostics(out)
    if last["step"] != step - 1 or not math.isclose(last["time"], time, rel_tol=1e-5):  # time printed %.6g
        failures.append(f"the last frame is step {last['step']} at t {last['time']}, not step {step - 1} at t {time}")
    if d["step"][-1] != step - 1 or not math.isclose(d["time"][-1], time, rel_tol=1e-5):
        failures.append(f"the last diagnostics row is step {d['step'][-1]} at t {d['time'][-1]}, not step {step - 1}")
    if d["retries"].sum() != 0 or d["newton_iterations"].sum() != 0:
        failures.append("the free-fall steps before the failure retried or iterated: "
                        f"{d['retries'].sum()} retries, {d['newton_iterations'].sum()} Newton iterations")


def requested_dt(d, i, cfl, dx, end):
    """The dt the run asked for at row i (diagnostics_interval 1, frames only at the end): the
    adaptive step from the speed after the previous step, landing on time.end."""
    speed = d["max_speed"][i - 1]
    dt = min(DT_MAX, cfl * dx / speed) if speed > 0 else DT_MAX
    return min(dt, end - d["time"][i - 1])


def check_retry_succeed(args, work, failures):
    # Calibration. At dt_max = 1 ms the impact steps of the block need up to 4 Newton iterations
    # to the default tolerance 1e-6 (steps 9 and 10: after 3 iterations step 9's residual is still
    # 15x its tolerance), the settling steps 2-3, the free-fall steps none. With max_newton = 3
    # steps 9 and 10 fail at 1 ms and converge at 0.5 ms (measured: 6 Newton iterations each,
    # 3 + 3; no other step retries). cfl = 1: the speed never limits dt (1 cm / 3.07 m/s = 3.3 ms
    # > dt_max), so every row's dt is dt_max (or the last step to time.end) / 2^retries.
    out = os.path.join(work, "out")
    cfl, dx, end, max_newton = 1.0, 0.01, 0.05, 3
    p = firn(args, BLOCK, out, [f"implicit.max_newton={max_newton}", f"time.cfl={cfl}", f"output.interval={end}"])
    if p.returncode != 0:
        failures.append(f"exit status {p.returncode}, expected 0")
        return
    check_conserved(out, failures)
    d = firn_frames.load_diagnostics(out)
    if d["retries"].sum() < 1:
        failures.append("no step was retried: the calibration above no longer holds")
    for i in range(1, len(d)):
        r, newton = int(d["retries"][i]), int(d["newton_iterations"][i])
        want = requested_dt(d, i, cfl, dx, end) / 2 ** r
        if not math.isclose(d["dt"][i], want, rel_tol=1e-9):
            failures.append(f"step {d['step'][i]}: dt {d['dt'][i]!r} with {r} retries, expected {want!r}")
        # Each failed attempt ran all max_newton iterations; the last converged in at most that.
        if r > 0 and not max_newton * r < newton <= max_newton * (r + 1):
            failures.append(f"step {d['step'][i]}: {newton} Newton iterations for {r} retries")
        if r > 0:
            print(f"step {d['step'][i]}: {r} retries, dt {d['dt'][i]:.3g} s = dt_max / {2 ** r}, {newton} Newton "
                  f"iterations")


# ---------------------------------------------------------------- 2. PETSc options
def log_view_counts(stdout):
    """Event name -> count (max over ranks) from -log_view's table."""
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(Firn\w+)\s+(\d+) ", stdout, re.M)}


def check_petsc_options(args, work, failures):
    # 20 steps: 6 of free fall, the impact and the settling.
    end = ["time.end=0.02"]
    cg = firn(args, BLOCK, os.path.join(work, "cg"), end,
              ["-implicit_snes_monitor", "-implicit_ksp_converged_reason", "-log_view"])
    minres = firn(args, BLOCK, os.path.join(work, "minres"), end, ["-implicit_ksp_type", "minres",
                                                                     "-implicit_ksp_view"])
    if cg.returncode != 0 or minres.returncode != 0:
        failures.append(f"exit status {cg.returncode} (CG, monitors, -log_view), {minres.returncode} (MINRES)")
        return
    d = firn_frames.load_diagnostics(os.path.join(work, "cg"))
    steps, newton, krylov = len(d) - 1, int(d["newton_iterations"].sum()), int(d["krylov_iterations"].sum())
    print(f"CG run: {steps} steps, {newton} Newton, {krylov} Krylov iterations, {int(d['retries'].sum())} retries")
    if newton == 0 or d["retries"].sum() != 0:
        failures.append("the CG run did no Newton iteration or retried: the comparison below means nothing")
    # The monitors: one norm per Newton iterate (iteration 0 included) of every solve, one
    # reason per linear solve (one per Newton iteration).
    norms = len(re.findall(r"^\s*\d+ SNES Function norm [0-9.eE+-]+", cg.stdout, re.M))
    reasons = len(re.findall(r"^\s*Linear implicit_ solve converged due to \w+ iterations \d+", cg.stdout, re.M))
    if norms != steps + newton:
        failures.append(f"-implicit_snes_monitor printed {norms} 'SNES Function norm' lines, expected {steps + newton}")
    if reasons != newton:
        failures.append(f"-implicit_ksp_converged_reason printed {reasons} converged linear solves, expected {newton}")
    counts = log_view_counts(cg.stdout)
    print("-log_view:", {e: counts.get(e) for e in EVENTS})
    missing = [e for e in EVENTS if counts.get(e, 0) < 1]
    if missing:
        failures.append(f"-log_view lacks the events {missing}")
    else:
        # One solve per step, one Jacobian (PC set-up) per Newton iteration, a Hessian action per
        # Krylov iteration (plus at most one per linear solve), a residual per Newton iterate.
        if counts["FirnImplicitSolve"] != steps or counts["FirnImplicitPCSetUp"] != newton:
            failures.append(f"-log_view: {counts['FirnImplicitSolve']} solves, {counts['FirnImplicitPCSetUp']} "
                            f"PC set-ups; expected {steps} and {newton}")
        if not krylov <= counts["FirnImplicitHessian"] <= krylov + newton:
            failures.append(f"-log_view: {counts['FirnImplicitHessian']} Hessian actions for {krylov} Krylov "
                            "iterations")
        if counts["FirnImplicitResidual"] < steps + newton or counts["FirnImplicitEnergy"] < newton:
            failures.append(f"-log_view: {counts['FirnImplicitResidual']} residuals, {counts['FirnImplicitEnergy']} "
                            f"energies for {steps} steps and {newton} Newton iterations")
    if not re.search(r"^\s*type: minres$", minres.stdout, re.M):
        failures.append("-implicit_ksp_view does not show a MINRES solver")
    # Both Krylov methods solve each Newton step to the same relative 1e-4 and Newton stops at
    # the same |residual| <= implicit.tolerance x the momentum scale, so the velocities, and the
    # positions made of them, agree to about that tolerance relative to the motion. Allowed:
    # max |x_CG - x_MINRES| <= 10 x implicit.tolerance (1e-6) x the largest displacement.
    # Measured 1.2e-10 m over a 0.022 m displacement (5.6e-9 relative).
    a = firn_frames.load_frame(firn_frames.list_frames(os.path.join(work, "cg"))[-1].path)
    b = firn_frames.load_frame(firn_frames.list_frames(os.path.join(work, "minres"))[-1].path)
    a0 = firn_frames.load_frame(firn_frames.list_frames(os.path.join(work, "cg"))[0].path)
    if not np.array_equal(np.sort(a["id"]), np.sort(b["id"])):
        failures.append("the CG and MINRES runs end with different particles")
        return
    diff = np.linalg.norm(by_id(a, "position") - by_id(b, "position"), axis=1).max()
    moved = np.linalg.norm(by_id(a, "position") - by_id(a0, "position"), axis=1).max()
    allowed = 10 * 1e-6 * moved
    print(f"MINRES vs CG: max position difference {diff:.3e} m, allowed {allowed:.3e} m "
          f"(largest displacement {moved:.4f} m)")
    if not diff <= allowed:
        failures.append(f"MINRES and CG positions differ by {diff:.3e} m > {allowed:.3e} m")


# ---------------------------------------------------------------- 3. snow and sand at 10x dt
def explicit_dt(out):
    """The largest step the explicit run of OUT took."""
    return float(firn_frames.load_diagnostics(out)["dt"][1:].max())


def check_steps(out, dt_explicit, factor, failures):
    """Every step of the implicit run of OUT but the last (cut to land on time.end) is at least
    FACTOR x the explicit run's largest step: none was halved either."""
    d = firn_frames.load_diagnostics(out)
    short = d["dt"][1:-1] < factor * dt_explicit * (1 - 1e-12)
    print(f"implicit: {d['step'][-1]} steps of {d['dt'][1]:.4g} s ({d['dt'][1] / dt_explicit:.2f}x the explicit "
          f"{dt_explicit:.4g} s), {int(d['newton_iterations'].sum())} Newton, {int(d['krylov_iterations'].sum())} "
          f"Krylov iterations, {int(d['retries'].sum())} retries")
    if short.any() or d["retries"].sum() != 0:
        failures.append(f"{int(short.sum())} implicit steps below {factor}x the explicit dt, "
                        f"{int(d['retries'].sum())} retries")


def check_band(name, value, reference, low, high, failures, note=""):
    """value / reference - 1 within [low, high]."""
    rel = value / reference - 1
    ok = low <= rel <= high
    print(f"  {name}: implicit {value:.4f}, explicit {reference:.4f} ({rel:+.1%}, allowed {low:+.0%} .. {high:+.0%})"
          f"{note}{'' if ok else '  FAIL'}")
    if not ok:
        failures.append(f"{name}: implicit {value:.4f} is {rel:+.1%} from the explicit {reference:.4f}")


# Statistics of the snow's Jp compared by check_snowball, with the bands allowed at 1x and at 10x
# the explicit dt (implicit / explicit - 1). Measured at 1x: compaction +0.3 %, median +1.5 %,
# minimum -4.3 %, mean -7.5 %; at 10x: +1.0 %, +6.0 %, -33.5 %, -8.7 % (with the floor's friction
# after the solve, as before: +1.4 %, +6.2 %, -40 %, -55 %). Halving the explicit run's own dt
# (cfl 0.2) moves the mean by -16 % and the others by less than 2 %. So:
#  - compaction mean(min(Jp, 1)), the volume the impact took (what hardens the snow): 2 % at 1x,
#    3 % at 10x;
#  - median: 5 % and 10 %;
#  - minimum: 10 % at 1x; at 10x -50 % .. +10 %, a recorded gap: about 1.5 % of the particles,
#    2-5 cells above the floor, are crushed during the impact to Jp 0.31-0.45 (1 % quantile 0.43
#    against the explicit 0.60). At 0.5 cm cells (not run here) the minimum is 0.17 against 0.49;
#  - mean: 20 % at 1x and at 10x (the torn tail, Jp up to 75 in 35 % of the particles, is
#    chaotic: see the explicit runs above). It was a gap at 10x (-55 %) while the floor's
#    friction came after the solve: the ball slid on, the floor took half the horizontal
#    momentum the explicit impact takes from it. The friction is now in the solve, with the
#    normal impulses lagged (implicit.lagged_solves = 2; with 1 solve, from the predictor: +35 %).
JP_STATS = [
    ("compaction mean(min(Jp, 1))", lambda j: np.minimum(j, 1).mean(), {1: (-0.02, 0.02), 10: (-0.03, 0.03)}),
    ("median", np.median, {1: (-0.05, 0.05), 10: (-0.10, 0.10)}),
    ("minimum", np.min, {1: (-0.10, 0.10), 10: (-0.50, 0.10)}),
    ("mean", np.mean, {1: (-0.20, 0.20), 10: (-0.20, 0.20)}),
]
RECORDED_GAPS = {("minimum", 10)}


def check_snowball(args, work, failures):
    # inputs/snowball.toml (5 m/s onto a floor with friction 0.3) at 1 cm cells (812 particles),
    # to t = 0.2 s: the ball hits at t = 0.05 s, compacts (Jp < 1) and tears (Jp > 1) by 0.1 s.
    # The explicit dt is set by the wave speed of snow at the hardening cap (sqrt(20) x 19.7 m/s):
    # 4.4e-5 s. The implicit runs take fixed steps of 10x that (the check) and of 1x (the same
    # physics at the same dt: what the 10x run's gaps owe to the large step).
    sets = ["domain.cell_size=0.01", "time.end=0.2", "output.interval=0.05"]
    explicit = os.path.join(work, "explicit")
    if firn(args, SNOWBALL, explicit, sets).returncode != 0:
        failures.append("the explicit run failed")
        return
    dt = explicit_dt(explicit)
    a = check_conserved(explicit, failures)
    for factor in (10, 1):
        implicit = os.path.join(work, f"implicit_{factor}x")
        if firn(args, SNOWBALL, implicit, sets + [IMPLICIT, f"time.dt={factor * dt!r}"]).returncode != 0:
            failures.append(f"the implicit run at {factor}x the explicit dt failed")
            continue
        check_steps(implicit, dt, factor, failures)
        b = check_conserved(implicit, failures, reference=a)
        print(f"Jp at t = {b['time']} s ({len(b['Jp'])} particles), implicit at {factor}x the explicit dt:")
        for name, statistic, bands in JP_STATS:
            gap = " (recorded gap)" if (name, factor) in RECORDED_GAPS else ""
            check_band(name, statistic(b["Jp"]), statistic(a["Jp"]), *bands[factor], failures, gap)


def check_column_collapse(args, work, failures):
    # The a = 0.5 case of tests/column_collapse.py at its CI cell size (5 mm cells, t_end 0.707 s)
    # with 4 particles per cell (3200 particles; the validation's 16 make the deposit converge,
    # this compares two integrators on the same particles); explicit dt 1.17e-4 s (the wave speed
    # of the sand, 17 m/s), the implicit run takes fixed steps of 10x that.
    case = column_collapse.Case(0.5, column_collapse.ci_cells(0.5), 0.005, ppc=4)
    # A diagnostics row every step (the scene has one every 20): the explicit run's largest dt.
    cc_args = argparse.Namespace(firn=args.firn, ranks=args.ranks, set=["output.diagnostics_interval=1"],
                                 timeout=600)
    explicit = column_collapse.run_case(cc_args, case, os.path.join(work, "explicit"))
    if explicit is None:
        failures.append("the explicit run failed")
        return
    dt = explicit_dt(explicit[0])
    cc_args.set += [IMPLICIT, f"time.dt={10 * dt!r}"]
    implicit = column_collapse.run_case(cc_args, case, os.path.join(work, "implicit"))
    if implicit is None:
        failures.append("the implicit run failed")
        return
    check_steps(implicit[0], dt, 10, failures)
    a = check_conserved(explicit[0], failures)
    b = check_conserved(implicit[0], failures, reference=a)
    (la, ha, _), (lb, hb, _) = (column_collapse.measure(f["position"], case.dx, case.ppc) for f in (a, b))
    print(f"deposit at t = {b['time']} s (column_collapse.py's measurement), Lube 2005 runout "
          f"{column_collapse.lube_runout(case.a):.3f}:")
    # Measured (implicit vs explicit, 2 ranks): runout (L_inf - L0)/L0 0.745 vs 0.709 (+5.2 %),
    # final height 0.499 vs 0.498 L0 (+0.3 %), 16 Newton iterations per step (2 lagged solves).
    # The sand flows inside the solve (DruckerPrager::freeze_flow) and the floor's friction is in
    # it too; with the elastic law in the solve and the return mapping and the friction after it
    # the runout was 0.270 (-62 %): the sand crept, as if viscous. The runout is sensitive to the
    # path: +10 to +14 % with the flow in the solve and the friction after it, -18 to -24 % with
    # 1 lagged solve (the predictor's normal impulses: too much friction), +5 to +14 % with 2
    # solves and other stick speeds. The explicit reference is itself not converged in dt (at
    # 1 cm cells: 0.61, 0.54, 0.48, 0.43 at cfl 0.4, 0.2, 0.1, 0.05). Hence +-20 %.
    check_band("runout (L_inf - L0)/L0", (lb - case.l0) / case.l0, (la - case.l0) / case.l0, -0.20, 0.20,
               failures)
    check_band("final height H_inf/L0", hb / case.l0, ha / case.l0, -0.10, 0.10, failures)


if __name__ == "__main__":
    sys.exit(firn_run.check_main({"retry_stop": check_retry_stop, "retry_succeed": check_retry_succeed,
                                  "petsc_options": check_petsc_options, "snowball": check_snowball,
                                  "column_collapse": check_column_collapse}, __doc__))
