#!/usr/bin/env python3
"""Checkpoint and restart end to end, through the firn command under mpirun.

    restart_cli.py CHECK FIRN WORKDIR [--ranks N]

CHECK is one of:
  bit_identical  a run stopped and restarted leaves the same output as one that never stopped,
                 bit for bit (frames in file order, particles.xmf, diagnostics.csv but its
                 wall_seconds column, the last checkpoint's particles and split): stopped between
                 two frames and continued; stopped on a frame's step, continued, stopped again
                 50 steps later and continued (a restart of a restarted run); for an elastic
                 and fluid scene, a snow and sand scene, and the implicit integrator
  kill           SIGKILL at each point of a checkpoint write (test hook
                 FIRN_TEST_CHECKPOINT_KILL): --restart latest then continues from the previous
                 checkpoint (or the new one, once renamed) to the same end as an uninterrupted
                 run; output.checkpoints_kept = 2 after 5 checkpoints leaves exactly 2, both
                 loadable
  bad_input      a missing, truncated, corrupt, incomplete checkpoint, one of another scene, of
                 another dimension, of a newer format version, --restart latest without any,
                 a bad --max-wall: exit 1, a message naming the file and the problem, and
                 nothing in the output directory changed; --restart auto without a checkpoint
                 starts afresh
  signals        SIGTERM to one rank mid-run: exit 4, a checkpoint and a last frame, and the
                 restart reaches the uninterrupted run's last frame; --max-wall stops in time
                 with a checkpoint (exit 4); a second signal ends the run at once
The stop at an exact step goes through the signal path itself: FIRN_TEST_SIGNAL_AT_STEP=STEP:RANK
makes that rank raise SIGTERM in that step.

Exit status 0 when every check of CHECK passes, 1 otherwise; each failure is printed.
"""
import csv
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import firn_frames  # noqa: E402
import firn_run  # noqa: E402

SMALL = os.path.join(HERE, "scenes", "small_2d.toml")        # jelly and water, explicit
PLASTIC = os.path.join(HERE, "scenes", "plastic_2d.toml")    # snow and sand, explicit
BLOCK = os.path.join(HERE, "scenes", "implicit_block_2d.toml")  # implicit
GRID3D = os.path.join(HERE, "scenes", "grid_freefall_3d.toml")  # a 3-D scene
SCENES = {
    # scene, overrides: each about 200-400 steps
    "elastic": (SMALL, ["time.end=0.25", "output.interval=0.02"]),
    "plastic": (PLASTIC, ["time.end=0.05", "time.dt=1e-4", "output.interval=0.004"]),
    "implicit": (BLOCK, ["time.end=0.12", "output.interval=0.01"]),
}


def firn(args, scene, out, sets=(), extra=(), env=None, ranks=None, timeout=600):
    cmd = [scene, "--output", out]
    for s in sets:
        cmd += ["--set", s]
    p, _ = firn_run.run(firn_run.firn_command(args.firn, ranks or args.ranks, cmd + list(extra)), timeout=timeout,
                        env=firn_run.mpi_env(OMPI_MCA_mpi_yield_when_idle="1", **(env or {})))
    return p


def frame_files(out):
    return sorted(f for f in os.listdir(out) if f.startswith("particles_") and f.endswith(".h5"))


def checkpoints(out):
    return sorted(f for f in os.listdir(out) if f.startswith("checkpoint_") and f.endswith(".h5"))


def same_h5(a, b, groups=None, skip=()):
    """'' if the datasets (and root attributes) of two HDF5 files are bit for bit the same, in
    file order; else the first difference."""
    with h5py.File(a, "r") as x, h5py.File(b, "r") as y:
        for name in ("time", "step", "dim", "particles"):
            if name in x.attrs and not np.array_equal(x.attrs[name], y.attrs.get(name)):
                return f"attribute {name}: {x.attrs[name]} vs {y.attrs.get(name)}"
        names = []
        x.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in names:
            if groups and not any(n.startswith(g + "/") for g in groups) or n in skip:
                continue
            if n not in y:
                return f"{n} missing"
            u, v = x[n][()], y[n][()]
            if u.dtype != v.dtype or u.shape != v.shape or u.tobytes() != v.tobytes():
                return f"{n} differs"
        for g in groups or ():
            for k, v in x[g].attrs.items():
                if not np.array_equal(v, y[g].attrs.get(k)):
                    return f"{g} attribute {k} differs"
    return ""


def diagnostics_rows(out):
    with open(os.path.join(out, "diagnostics.csv")) as f:
        rows = list(csv.reader(f))
    wall = rows[0].index("wall_seconds")
    return [r[:wall] + r[wall + 1:] for r in rows]


def compare_outputs(ref, got, failures, what, last_checkpoint=True):
    """The output of a stopped-and-restarted run (got) against an uninterrupted one (ref)."""
    fr, fg = frame_files(ref), frame_files(got)
    if fr != fg:
        failures.append(f"{what}: frames {fg}, the uninterrupted run wrote {fr}")
        return
    for f in fr:
        d = same_h5(os.path.join(ref, f), os.path.join(got, f))
        if d:
            failures.append(f"{what}: {f}: {d}")
    for index in ("particles.xmf",):
        if open(os.path.join(ref, index)).read() != open(os.path.join(got, index)).read():
            failures.append(f"{what}: {index} differs")
    dr, dg = diagnostics_rows(ref), diagnostics_rows(got)
    if dr != dg:
        first = next((i for i, (a, b) in enumerate(zip(dr, dg)) if a != b), min(len(dr), len(dg)))
        failures.append(f"{what}: diagnostics.csv differs ({len(dg)} rows, {len(dr)} uninterrupted; first at row {first})")
    if last_checkpoint:
        cr, cg = checkpoints(ref), checkpoints(got)
        if not cr or not cg or cr[-1] != cg[-1]:
            failures.append(f"{what}: last checkpoints {cg[-1:]} and {cr[-1:]}")
        else:
            d = same_h5(os.path.join(ref, cr[-1]), os.path.join(got, cg[-1]), groups=("particles", "layout"))
            if d:
                failures.append(f"{what}: {cr[-1]}: {d}")
    print(f"{what}: compared {len(fr)} frames, {len(dr)} diagnostics rows")


def frame_step(path):
    with h5py.File(path, "r") as f:
        return int(f.attrs["step"])


def frame_steps(out):
    return [frame_step(f.path) for f in firn_frames.list_frames(out)]


# ---------------------------------------------------------------- bit_identical
def check_bit_identical(args, work, failures):
    for name, (scene, sets) in SCENES.items():
        # The uninterrupted run, with a checkpoint at the end (checkpoint_interval = time.end).
        end = float(next(s for s in sets if s.startswith("time.end=")).split("=")[1])
        sets = sets + [f"output.checkpoint_interval={end}"]
        ref = os.path.join(work, name, "uninterrupted")
        p = firn(args, scene, ref, sets)
        if p.returncode != 0:
            failures.append(f"{name}: the uninterrupted run exited {p.returncode}")
            continue
        steps = frame_steps(ref)
        on_frame = steps[len(steps) // 2]
        between = on_frame + 7 if on_frame + 7 not in steps else on_frame + 5
        total = steps[-1]
        print(f"{name}: {total} steps, frames at steps {steps}; stops at {between}, and {on_frame} then {on_frame + 50}")
        plans = {"between_frames": [between], "on_frame_twice": [on_frame, on_frame + 50]}
        for plan, stops in plans.items():
            out = os.path.join(work, name, plan)
            for k, stop in enumerate(stops + [None]):
                env = {"FIRN_TEST_SIGNAL_AT_STEP": f"{stop}:{k % args.ranks}"} if stop else {}
                p = firn(args, scene, out, sets, ["--restart", "auto"], env=env)
                want = 4 if stop else 0
                if p.returncode != want:
                    failures.append(f"{name} {plan}: run {k} exited {p.returncode}, expected {want}")
                    break
                if stop and f"checkpoint: step={stop} " not in p.stdout:
                    failures.append(f"{name} {plan}: no checkpoint line for step {stop}: {p.stdout[-500:]}")
            else:
                compare_outputs(ref, out, failures, f"{name} {plan}")


# ---------------------------------------------------------------- kill
def check_kill(args, work, failures):
    scene, sets = SCENES["elastic"]
    ref = os.path.join(work, "uninterrupted")
    if firn(args, scene, ref, sets).returncode != 0:
        failures.append("the uninterrupted run failed")
        return
    for point in ("created", "particles", "complete", "renamed"):
        out = os.path.join(work, point)
        # 1. Stopped at step 60 with a checkpoint.
        p = firn(args, scene, out, sets, env={"FIRN_TEST_SIGNAL_AT_STEP": "60:1"})
        if p.returncode != 4:
            failures.append(f"{point}: the first run exited {p.returncode}, expected 4")
            continue
        # 2. Continued, and killed while writing the next checkpoint (at step 120).
        p = firn(args, scene, out, sets, ["--restart", "latest"],
                 env={"FIRN_TEST_SIGNAL_AT_STEP": "120:0", "FIRN_TEST_CHECKPOINT_KILL": point})
        if p.returncode in (0, 4):
            failures.append(f"{point}: the killed run exited {p.returncode}")
        left = sorted(os.listdir(out))
        expected = ["checkpoint_000060.h5", "checkpoint_000120.h5"] if point == "renamed" else ["checkpoint_000060.h5"]
        if checkpoints(out) != expected:
            failures.append(f"{point}: checkpoints after the kill {checkpoints(out)}, expected {expected}")
        # 3. --restart latest: from step 60 (or 120 once renamed), to the same end.
        p = firn(args, scene, out, sets, ["--restart", "latest"])
        start = 120 if point == "renamed" else 60
        if p.returncode != 0 or f"(step {start}," not in p.stdout:
            failures.append(f"{point}: the restart exited {p.returncode}, from {start}? {p.stdout[-400:]}")
            continue
        if any(f.endswith(".tmp") for f in os.listdir(out)):
            failures.append(f"{point}: temporary files left after the restart: {os.listdir(out)} (after kill: {left})")
        compare_outputs(ref, out, failures, f"killed at '{point}'", last_checkpoint=False)

    # checkpoints_kept = 2 after 5 checkpoints: exactly 2, both loadable (firn --check reads one
    # completely: header, particles, checksums).
    out = os.path.join(work, "kept")
    p = firn(args, scene, out, sets + ["output.checkpoint_interval=0.05", "output.checkpoints_kept=2"])
    lines = [line for line in p.stdout.splitlines() if line.startswith("checkpoint: ")]
    if p.returncode != 0 or len(lines) != 5:
        failures.append(f"checkpoints_kept: exit {p.returncode}, {len(lines)} checkpoint lines (expected 5)")
    kept = checkpoints(out)
    if len(kept) != 2 or not lines or not lines[-1].endswith(kept[-1]):
        failures.append(f"checkpoints_kept = 2 left {kept}")
    for c in kept:
        p = firn(args, scene, out, sets + ["time.end=1.0"], ["--restart", os.path.join(out, c), "--check"])
        if p.returncode != 0 or "restart: from" not in p.stdout:
            failures.append(f"kept checkpoint {c} does not load: exit {p.returncode}")


# ---------------------------------------------------------------- bad_input
def snapshot(directory):
    return sorted((os.path.relpath(os.path.join(d, f), directory), os.stat(os.path.join(d, f)).st_size,
                   os.stat(os.path.join(d, f)).st_mtime_ns) for d, _, fs in os.walk(directory) for f in fs)


def check_bad_input(args, work, failures):
    scene, sets = SCENES["elastic"]
    good = os.path.join(work, "good")
    if firn(args, scene, good, sets, env={"FIRN_TEST_SIGNAL_AT_STEP": "40:0"}).returncode != 4:
        failures.append("could not make a checkpoint")
        return
    source = os.path.join(good, "checkpoint_000040.h5")

    def damaged(case, change):
        """A copy of the good output directory with its checkpoint changed by change(path)."""
        d = os.path.join(work, case)
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(good, d)
        path = os.path.join(d, "checkpoint_000040.h5")
        change(path)
        return d, path

    def truncate(path):
        size = os.path.getsize(path)
        with open(path, "r+b") as f:
            f.truncate(size // 2)

    def corrupt(path):
        with h5py.File(path, "r") as f:
            offset = f["particles/v"].id.get_offset()
        with open(path, "r+b") as f:
            f.seek(offset + 100)
            byte = f.read(1)
            f.seek(offset + 100)
            f.write(bytes([byte[0] ^ 0xFF]))

    def newer(path):
        with h5py.File(path, "r+") as f:
            f.attrs["format_version"] = np.int32(99)

    def incomplete(path):
        with h5py.File(path, "r+") as f:
            del f.attrs["complete"]

    def no_checkpoint(path):
        os.remove(path)

    cases = [
        ("missing", None, lambda d, p: [scene, sets, ["--restart", os.path.join(d, "checkpoint_000999.h5")]],
         "checkpoint_000999.h5: no such checkpoint file"),
        ("truncated", truncate, lambda d, p: [scene, sets, ["--restart", p]], "not a readable HDF5 file"),
        ("corrupt", corrupt, lambda d, p: [scene, sets, ["--restart", p]], "particles/v: checksum mismatch"),
        ("newer_format", newer, lambda d, p: [scene, sets, ["--restart", "latest"]], "written by a newer Firn"),
        ("incomplete", incomplete, lambda d, p: [scene, sets, ["--restart", p]], "incomplete checkpoint"),
        ("other_scene", lambda p: None,
         lambda d, p: [scene, sets + ["materials.jelly.youngs_modulus=2e5"], ["--restart", "latest"]],
         "materials.jelly.youngs_modulus: 100000 in the checkpoint, 200000 in the scene"),
        ("other_dimension", lambda p: None, lambda d, p: [GRID3D, [], ["--restart", p]], "a 2-D checkpoint, the scene"),
        ("latest_without_any", no_checkpoint, lambda d, p: [scene, sets, ["--restart", "latest"]],
         "--restart latest: no checkpoint in"),
        ("bad_max_wall", lambda p: None, lambda d, p: [scene, sets, ["--restart", "latest", "--max-wall", "-3"]],
         "--max-wall -3: not a number of seconds"),
    ]
    for case, change, command, message in cases:
        d, path = damaged(case, change or (lambda p: None))
        before = snapshot(d)
        scene_file, case_sets, extra = command(d, path)
        p = firn(args, scene_file, d, case_sets, extra)
        err = p.stderr
        if p.returncode != 1:
            failures.append(f"{case}: exit status {p.returncode}, expected 1")
        if message not in err or err.count("firn: error:") != 1:
            failures.append(f"{case}: expected one error with '{message}', got: {err[-600:]}")
        if snapshot(d) != before:
            failures.append(f"{case}: the output directory changed")
        print(f"{case}: {err.strip().splitlines()[0][:200] if err.strip() else '(no message)'}")
    # --restart auto without a checkpoint starts afresh, and equals a plain run.
    fresh = os.path.join(work, "auto_fresh")
    p = firn(args, scene, fresh, sets, ["--restart", "auto"])
    plain = os.path.join(work, "plain")
    firn(args, scene, plain, sets)
    if p.returncode != 0 or "starting at step 0" not in p.stdout:
        failures.append(f"--restart auto without a checkpoint: exit {p.returncode}: {p.stdout[-300:]}")
    else:
        compare_outputs(plain, fresh, failures, "--restart auto, fresh", last_checkpoint=False)


# ---------------------------------------------------------------- signals
def start(args, scene, out, sets, extra=()):
    cmd = firn_run.firn_command(args.firn, args.ranks, [scene, "--output", out] +
                                sum([["--set", s] for s in sets], []) + list(extra))
    print("$", " ".join(cmd), "&", flush=True)
    return subprocess.Popen(cmd, env=firn_run.mpi_env(OMPI_MCA_mpi_yield_when_idle="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for_ranks(proc, firn_path, out, count):
    """Waits until every rank runs and the run has written frame 1; returns the rank pids."""
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        pids = firn_run.rank_pids(proc.pid, firn_path)
        if len(pids) == count and os.path.exists(os.path.join(out, "particles_000001.h5")):
            return pids
        time.sleep(0.05)
    return []


def check_signals(args, work, failures):
    scene, sets = SMALL, ["time.end=3.0", "output.interval=0.05"]
    # 1. SIGTERM to one rank (the last) while it steps.
    out = os.path.join(work, "sigterm")
    proc = start(args, scene, out, sets)
    pids = wait_for_ranks(proc, args.firn, out, args.ranks)
    if not pids:
        failures.append("the ranks were not found running")
        proc.kill()
        return
    os.kill(pids[-1], signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    print(stderr.strip().splitlines()[0] if stderr.strip() else "")
    frames = firn_frames.list_frames(out)
    if proc.returncode != 4 or "firn: stopped by a signal at step" not in stderr:
        failures.append(f"SIGTERM: exit {proc.returncode}, expected 4 with 'stopped by a signal': {stderr[-500:]}")
    elif not checkpoints(out) or int(checkpoints(out)[-1][11:-3]) != frame_step(frames[-1].path):
        failures.append(f"SIGTERM: checkpoints {checkpoints(out)}, last frame at step {frame_step(frames[-1].path)}")
    else:
        stop_time = float(frames[-1].time)
        # The restart continues to a time.end just after the stop; so does an uninterrupted run.
        end = [f"time.end={stop_time + 0.02!r}"]
        p = firn(args, scene, out, sets[1:] + end, ["--restart", "latest"])
        ref = os.path.join(work, "sigterm_uninterrupted")
        firn(args, scene, ref, sets[1:] + end)
        if p.returncode != 0:
            failures.append(f"SIGTERM: the restart exited {p.returncode}")
        else:
            compare_outputs(ref, out, failures, "SIGTERM to one rank, restarted", last_checkpoint=False)

    # 2. --max-wall: stops before the budget with a checkpoint.
    out = os.path.join(work, "max_wall")
    budget = 6.0
    t0 = time.time()
    p = firn(args, scene, out, ["time.end=1000.0", "output.interval=0.5"], ["--max-wall", str(budget)])
    wall = time.time() - t0
    print(f"--max-wall {budget}: exit {p.returncode} after {wall:.1f} s")
    if p.returncode != 4 or "stopped by the wall-time budget" not in p.stderr or not checkpoints(out):
        failures.append(f"--max-wall: exit {p.returncode}, checkpoints {checkpoints(out)}: {p.stderr[-400:]}")
    else:
        # Firn's own clock when it stopped (checkpoint and last frame written), from its message:
        # within the budget. The whole command takes longer by mpirun's start and the process's
        # end (about 1 s here, several under the sanitizers' leak check).
        m = re.search(r"stopped by the wall-time budget \(([0-9.]+) s, at ([0-9.]+) s\)", p.stderr)
        if not m or float(m.group(2)) > budget:
            failures.append(f"--max-wall {budget}: stopped at {m.group(2) if m else '?'} s of firn's clock")
        elif wall > budget + 30:
            failures.append(f"--max-wall {budget}: the command took {wall:.1f} s")
        else:
            print(f"--max-wall {budget}: stopped at {m.group(2)} s of firn's clock")

    # 3. A second signal: the process ends at once (128 + the signal), no clean stop. Two
    #    different signals: two of the same, sent back to back, may arrive as one.
    out = os.path.join(work, "twice")
    proc = start(args, scene, out, sets)
    pids = wait_for_ranks(proc, args.firn, out, args.ranks)
    if pids:
        os.kill(pids[0], signal.SIGTERM)
        os.kill(pids[0], signal.SIGINT)
        proc.communicate(timeout=120)
        if proc.returncode in (0, 4):
            failures.append(f"two signals: exit {proc.returncode}, expected the abrupt end")
        print(f"two signals: exit {proc.returncode}")
    else:
        proc.kill()
        failures.append("two signals: the ranks were not found running")


if __name__ == "__main__":
    sys.exit(firn_run.check_main({n[len("check_"):]: f for n, f in list(globals().items()) if n.startswith("check_")},
                                 __doc__))
