#!/usr/bin/env python3
"""Open faces end to end: material leaving the domain, through the firn command under mpirun.

    outflow_cli.py CHECK FIRN WORKDIR [--ranks N]

The scene is tests/scenes/outflow_2d.toml: a jelly block leaves through the open x_lower face
and a water disk through the open y_lower face, crossing the ranks' subdomains on the way.

CHECK is one of:
  conservation  on N ranks, with a diagnostics row every step and a frame every 0.01 s:
                at every row mass + mass_out = the initial mass to 1e-12 relative and
                particles + particles_out = the initial count exactly; mass_out and
                particles_out never decrease, and the run ends with particles out through both
                faces and some left in; in every frame no id twice, no position outside the
                domain, the count = the row's; between two frames no new id (a removed id never
                reappears), and the ids that went have exactly the mass and count by which
                mass_out and particles_out grew (1e-12). With N > 1 the same run on 1 rank: the
                same steps, particles and particles_out at every row exactly, mass_out to 1e-12,
                the same ids in every frame, and the summary line's particles_out and mass_out
  restart       a run stopped by a signal while material flows out (half of it gone), then
                --restart latest: diagnostics.csv (without wall_seconds) and every frame bit for
                bit those of the uninterrupted run; then the same checkpoint continued on another
                rank count (N -> 1, or 1 -> 2): particles and particles_out at every row equal to
                the uninterrupted run's, mass_out to 1e-12, the rows before the stop unchanged

Exit status 0 when every check of CHECK passes, 1 otherwise; each failure is printed.
"""
import os
import re
import sys

import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
sys.path.insert(0, HERE)
import firn_frames  # noqa: E402
import firn_run  # noqa: E402
import restart_cli  # noqa: E402  (firn(), compare_outputs())

SCENE = os.path.join(HERE, "scenes", "outflow_2d.toml")
SETS = ["output.diagnostics_interval=1", "output.interval=0.01"]
# The outflow fields come before the communication fields appended after them (README, "Console
# output"): not anchored at the line's end.
SUMMARY_OUT = re.compile(r"^summary: .* particles_out=(\d+) mass_out=([0-9.eE+-]+)(?: |$)", re.M)


def run(args, out, sets=(), ranks=None, extra=(), env=None):
    return restart_cli.firn(args, SCENE, out, list(SETS) + list(sets), extra, env=env, ranks=ranks)


def frames(out):
    """[(step, ids, masses, positions)] of every frame, in order."""
    result = []
    for ref in firn_frames.list_frames(out):
        f = firn_frames.load_frame(ref.path)
        ids = np.asarray(f["id"]).reshape(-1).astype(np.uint64)
        mass, x = np.asarray(f["mass"]).reshape(-1), np.asarray(f["position"]).reshape(len(ids), -1)
        result.append((f["step"], ids, mass, x))
    return result


def check_run(out, failures, what):
    """The conservation checks of one run's output; returns (diagnostics, frames)."""
    d = firn_frames.load_diagnostics(out)
    if "mass_out" not in d.dtype.names or "particles_out" not in d.dtype.names:
        failures.append(f"{what}: no mass_out, particles_out columns in diagnostics.csv")
        return d, []
    if list(d.dtype.names[-2:]) != ["mass_out", "particles_out"]:
        failures.append(f"{what}: mass_out, particles_out are not the last columns: {d.dtype.names}")
    n0, m0 = int(d["particles"][0]), float(d["mass"][0])
    if d["particles_out"][0] != 0 or d["mass_out"][0] != 0:
        failures.append(f"{what}: outflow at step 0")
    count = d["particles"] + d["particles_out"]
    if np.any(count != n0):
        i = int(np.argmax(count != n0))
        failures.append(f"{what}: step {d['step'][i]}: particles + particles_out = {count[i]}, initially {n0}")
    mass_err = np.abs(d["mass"] + d["mass_out"] - m0) / m0
    print(f"{what}: {len(d)} rows, {n0} particles, mass {m0:.6g}; at the end {d['particles'][-1]} in, "
          f"{d['particles_out'][-1]} out (mass_out {d['mass_out'][-1]:.6g}); worst |mass + mass_out - m0| / m0 = "
          f"{mass_err.max():.2e}")
    if mass_err.max() > 1e-12:
        failures.append(f"{what}: mass + mass_out off the initial mass by {mass_err.max():.2e} (allowed 1e-12)")
    if np.any(np.diff(d["particles_out"]) < 0) or np.any(np.diff(d["mass_out"]) < 0):
        failures.append(f"{what}: particles_out or mass_out decreased")
    if not (0 < d["particles_out"][-1] < n0):
        failures.append(f"{what}: {d['particles_out'][-1]} of {n0} particles out at the end (expected some, not all)")
    rows = {int(s): i for i, s in enumerate(d["step"])}
    fr = frames(out)
    seen_out = set()
    faces = {"x_lower": 0, "y_lower": 0}
    for k, (step, ids, mass, x) in enumerate(fr):
        if len(np.unique(ids)) != len(ids):
            failures.append(f"{what}: frame at step {step}: an id appears twice")
        if np.any(x[:, 0] < 0) or np.any(x[:, 0] > 1.0) or np.any(x[:, 1] < 0) or np.any(x[:, 1] > 0.5):
            failures.append(f"{what}: frame at step {step}: a particle outside the domain")
        if step not in rows or d["particles"][rows[step]] != len(ids):
            failures.append(f"{what}: frame at step {step}: {len(ids)} particles, no row with that count")
            continue
        if seen_out & set(ids.tolist()):
            failures.append(f"{what}: frame at step {step}: a removed id reappears")
        if k == 0:
            continue
        pstep, pids, pmass, px = fr[k - 1]
        new = np.setdiff1d(ids, pids)
        if len(new):
            failures.append(f"{what}: frame at step {step}: {len(new)} new ids, e.g. {new[:3]}")
        gone = ~np.isin(pids, ids)
        seen_out |= set(pids[gone].tolist())
        faces["x_lower"] += int(np.sum(gone & (px[:, 0] < 0.1)))
        faces["y_lower"] += int(np.sum(gone & (px[:, 1] < 0.1)))
        dn = int(d["particles_out"][rows[step]] - d["particles_out"][rows[pstep]])
        dm = float(d["mass_out"][rows[step]] - d["mass_out"][rows[pstep]])
        if int(gone.sum()) != dn:
            failures.append(f"{what}: steps {pstep}-{step}: {gone.sum()} ids gone, particles_out grew by {dn}")
        if abs(float(pmass[gone].sum()) - dm) > 1e-12 * m0:
            failures.append(f"{what}: steps {pstep}-{step}: the mass of the ids gone {pmass[gone].sum():.17g}, "
                            f"mass_out grew by {dm:.17g}")
    print(f"{what}: {len(fr)} frames; ids gone near x_lower {faces['x_lower']}, near y_lower {faces['y_lower']}")
    if fr and (faces["x_lower"] == 0 or faces["y_lower"] == 0):
        failures.append(f"{what}: no outflow through one of the open faces: {faces}")
    return d, fr


def compare_rows(da, db, failures, what):
    """Two runs' diagnostics: the same steps, particles and particles_out exactly, mass_out to
    1e-12 of the mass. False if the rows do not match up."""
    if len(da) != len(db) or np.any(da["step"] != db["step"]):
        failures.append(f"{what}: {len(da)} rows against {len(db)}, or other steps")
        return False
    for column in ("particles", "particles_out"):
        if np.any(da[column] != db[column]):
            i = int(np.argmax(da[column] != db[column]))
            failures.append(f"{what}: step {da['step'][i]}: {column} {da[column][i]} against {db[column][i]}")
    dm = np.abs(da["mass_out"] - db["mass_out"]).max() / float(da["mass"][0])
    print(f"{what}: {len(da)} rows; largest mass_out difference {dm:.2e} of the mass")
    if dm > 1e-12:
        failures.append(f"{what}: mass_out differs by {dm:.2e} of the mass (allowed 1e-12)")
    return True


def compare_runs(a, b, failures, what):
    """Two runs' diagnostics and frames (N ranks against 1): counts exact, mass_out to 1e-12,
    the same ids in every frame."""
    (da, fa), (db, fb) = a, b
    if not compare_rows(da, db, failures, what):
        return
    if len(fa) != len(fb) or any(not np.array_equal(np.sort(x[1]), np.sort(y[1])) for x, y in zip(fa, fb)):
        failures.append(f"{what}: the frames hold other ids")


def summary_outflow(p, failures, what):
    m = SUMMARY_OUT.search(p.stdout)
    if not m:
        failures.append(f"{what}: no particles_out, mass_out in the summary line")
        return None
    return int(m.group(1)), float(m.group(2))


# ---------------------------------------------------------------- conservation
def check_conservation(args, work, failures):
    runs = {}
    for ranks in sorted({args.ranks, 1}, reverse=True):
        out = os.path.join(work, f"np{ranks}")
        p = run(args, out, ranks=ranks)
        if p.returncode != 0:
            failures.append(f"{ranks} rank(s): exit {p.returncode}")
            return
        what = f"{ranks} rank(s)"
        runs[ranks] = check_run(out, failures, what)
        s = summary_outflow(p, failures, what)
        d = runs[ranks][0]
        if s and (s[0] != d["particles_out"][-1] or abs(s[1] - d["mass_out"][-1]) > 1e-12 * d["mass"][0]):
            failures.append(f"{what}: summary line {s}, last row {d['particles_out'][-1]}, {d['mass_out'][-1]}")
    if args.ranks > 1:
        compare_runs(runs[args.ranks], runs[1], failures, f"{args.ranks} ranks against 1")


# ---------------------------------------------------------------- restart
def check_restart(args, work, failures):
    end_sets = ["output.checkpoint_interval=0.25"]
    ref = os.path.join(work, "uninterrupted")
    if run(args, ref, end_sets).returncode != 0:
        failures.append("the uninterrupted run failed")
        return
    d = firn_frames.load_diagnostics(ref)
    final_out = int(d["particles_out"][-1])
    # Stop where about half of the outflow has gone, between two frames.
    stop = int(d["step"][int(np.argmax(d["particles_out"] >= final_out // 2))])
    frame_steps = restart_cli.frame_steps(ref)
    while stop in frame_steps:
        stop += 1
    print(f"stop at step {stop}, particles_out {d['particles_out'][stop]} of {final_out}")
    if not 0 < d["particles_out"][stop] < final_out:
        failures.append(f"the stop at step {stop} is not during the outflow")
    got = os.path.join(work, "stopped")
    p = run(args, got, end_sets, extra=["--restart", "auto"], env={"FIRN_TEST_SIGNAL_AT_STEP": f"{stop}:0"})
    if p.returncode != 4 or f"checkpoint: step={stop} " not in p.stdout:
        failures.append(f"the stopped run exited {p.returncode} (expected 4, a checkpoint at step {stop})")
        return
    other = os.path.join(work, "other_ranks")
    import shutil
    shutil.copytree(got, other)
    p = run(args, got, end_sets, extra=["--restart", "latest"])
    if p.returncode != 0:
        failures.append(f"the restart exited {p.returncode}")
        return
    restart_cli.compare_outputs(ref, got, failures, "restarted", last_checkpoint=True)
    dg = firn_frames.load_diagnostics(got)
    print(f"restarted: particles_out {dg['particles_out'][-1]} (uninterrupted {final_out})")
    # The same checkpoint on another rank count: the cumulative columns continue.
    ranks = 1 if args.ranks > 1 else 2
    p = run(args, other, end_sets, ranks=ranks, extra=["--restart", "latest"])
    if p.returncode != 0:
        failures.append(f"the restart on {ranks} rank(s) exited {p.returncode}")
        return
    do = firn_frames.load_diagnostics(other)
    if not compare_rows(do, d, failures, f"restart on {ranks} rank(s) against the uninterrupted run"):
        return
    before = do["step"] <= stop
    if np.any(do["mass_out"][before] != d["mass_out"][before]):
        failures.append(f"restart on {ranks} rank(s): rows before the stop changed")
    check_run(other, failures, f"restart on {ranks} rank(s)")


if __name__ == "__main__":
    sys.exit(firn_run.check_main({n[len("check_"):]: f for n, f in list(globals().items()) if n.startswith("check_")},
                                 __doc__))
