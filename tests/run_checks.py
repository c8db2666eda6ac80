#!/usr/bin/env python3
"""End-to-end checks of the `firn` command: run it (under mpirun) and inspect what it wrote.

    run_checks.py CHECK FIRN SCENE WORKDIR [--ranks N]

CHECK is one of:
  output     a normal run: exit 0, the summary line, frames that check_output.py accepts,
             every particle in every frame with its id once and the total mass unchanged
  blowup     a step far too large: non-zero exit, a message naming step, time and particle
             id, and the frames written before it still readable
  options    PETSc options: -log_view shows Firn's events; an unknown option is an error
             that writes nothing
  bad_np     a bad scene on several ranks: non-zero exit, the message printed once
  signal     SIGTERM to mpirun mid-run (a job's wall-time limit): every rank stops after the
             step, writes a last frame, says so; the output is complete and readable
  progress   progress lines (output.progress_seconds tiny: one per step) on N ranks report the
             particles of all ranks, as the summary line does, not rank 0's share
"""
import argparse
import os
import re
import shutil
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import firn_frames  # noqa: E402
import firn_run  # noqa: E402

SUMMARY = re.compile(r"^summary: steps=(\d+) particles=(\d+) stepping_seconds=([0-9.eE+-]+) "
                     r"particle_steps_per_second=([0-9.eE+-]+)(?: \S+=\S+)*$", re.M)


def run(args, ranks, extra, cwd):
    cmd = firn_run.firn_command(args.firn, ranks, [args.scene] + extra)
    p = subprocess.run(cmd, cwd=cwd, env=firn_run.mpi_env(), capture_output=True, text=True, timeout=600)
    print("$", " ".join(cmd), "->", p.returncode)
    return p


def fail(msg, p=None):
    print("FAIL:", msg)
    if p is not None:
        print("--- stdout\n" + p.stdout[-3000:] + "\n--- stderr\n" + p.stderr[-3000:])
    sys.exit(1)


def particle_count(args, work):
    p = run(args, 1, ["--check", "--output", os.path.join(work, "unused")], work)
    m = re.search(r"particles (\d+)", p.stdout)
    if p.returncode != 0 or not m:
        fail("--check did not report the particle count", p)
    if os.path.exists(os.path.join(work, "unused")):
        fail("--check created the output directory")
    return int(m.group(1))


def check_output(args, work):
    n = particle_count(args, work)
    out = os.path.join(work, "out")
    # An earlier run's frame must go, a user's file must stay.
    os.makedirs(out)
    for name in ("particles_000999.h5", "notes.txt"):
        open(os.path.join(out, name), "w").close()
    p = run(args, args.ranks, ["--output", out], work)
    if p.returncode != 0:
        fail("run failed", p)
    if os.path.exists(os.path.join(out, "particles_000999.h5")) or not os.path.exists(os.path.join(out, "notes.txt")):
        fail("a stale frame was kept, or a user's file removed")
    # scene.toml holds what ran: it is itself a valid scene with the same particles.
    q = subprocess.run([args.firn, os.path.join(out, "scene.toml"), "--check"], capture_output=True, text=True)
    if q.returncode != 0 or f"particles {n}" not in q.stdout:
        fail("scene.toml in the output is not the scene that ran: " + q.stdout + q.stderr)
    m = SUMMARY.search(p.stdout)
    if not m or int(m.group(2)) != n or int(m.group(1)) < 1:
        fail(f"no valid summary line for {n} particles", p)
    frames = firn_frames.list_frames(out)
    c = subprocess.run([sys.executable, os.path.join(HERE, "check_output.py"), out, "--expect-particles", str(n),
                        "--expect-frames", str(len(frames))], capture_output=True, text=True)
    print(c.stdout, c.stderr)
    if c.returncode != 0 or len(frames) < 3:
        fail("check_output.py rejected the output (or fewer than 3 frames)")
    first, last = firn_frames.load_frame(frames[0].path), firn_frames.load_frame(frames[-1].path)
    for f in (first, last):
        if sorted(f["id"].tolist()) != sorted(first["id"].tolist()) or len(set(f["id"].tolist())) != n:
            fail("ids differ between frames or are not unique")
        if not np.isclose(f["mass"].sum(), first["mass"].sum(), rtol=1e-12):
            fail("mass not conserved between frames")
    if last["step"] != int(m.group(1)):
        fail(f"last frame is step {last['step']}, the run made {m.group(1)}")
    # The values written are the particles' state: positions inside the domain, J > 0,
    # pressure = -tr(stress)/dim.
    dim = first["position"].shape[1]
    tr = np.trace(last["stress"], axis1=1, axis2=2)
    if not np.allclose(last["pressure"], -tr / dim, rtol=1e-9, atol=1e-9 * np.abs(tr).max()):
        fail("pressure is not -tr(stress)/dim")
    for name in args.expect_field:
        if name not in last:
            fail(f"the frame has no dataset {name}")
    if "Jp" in last and not ((last["Jp"] > 0).all() and (last["Jp"] != 1).any()):
        fail("Jp is not positive, or no snow particle ever yielded")
    if "log_volume_gain" in last and not (last["log_volume_gain"] >= 0).all():
        fail("log_volume_gain < 0 (the volume correction only stores volume gained)")
    if not (last["J"] > 0).all():
        fail("J <= 0 in the last frame")
    d = firn_frames.load_diagnostics(out)
    if len(d) < 2 or not np.allclose(d["mass"], d["mass"][0], rtol=1e-12) or (d["particles"] != n).any():
        fail("diagnostics.csv: particles or mass not constant")
    print("PASS output:", n, "particles,", len(frames), "frames")


def check_blowup(args, work):
    out = os.path.join(work, "out")
    p = run(args, args.ranks, ["--output", out, "--set", "time.dt=0.02", "--set", "output.interval=0.0"], work)
    if p.returncode == 0:
        fail("an unstable run exited 0", p)
    if not re.search(r"step \d+, time [0-9.e+-]+ s .*particle id \d+", p.stderr):
        fail("the error does not name step, time and particle id", p)
    frames = firn_frames.list_frames(out)
    c = subprocess.run([sys.executable, os.path.join(HERE, "check_output.py"), out], capture_output=True, text=True)
    if c.returncode != 0 or len(frames) < 1:
        fail("the frames written before the blow-up are not readable: " + c.stdout + c.stderr)
    print("PASS blowup:", p.stderr.strip().splitlines()[-1])


def check_options(args, work):
    out = os.path.join(work, "out")
    p = run(args, args.ranks, ["--output", out, "--set", "time.end=0.005", "-log_view"], work)
    if p.returncode != 0 or "FirnP2G" not in p.stdout or "FirnMigrate" not in p.stdout:
        fail("-log_view did not show Firn's events", p)
    bad = os.path.join(work, "bad")
    p = run(args, args.ranks, ["--output", bad, "-no_such_option", "3"], work)
    if p.returncode == 0 or "unknown option" not in p.stderr or "-no_such_option" not in p.stderr:
        fail("an unknown PETSc option was not an error naming it", p)
    if os.path.exists(bad):
        fail("a run with an unknown option wrote output")
    print("PASS options")


def check_bad_np(args, work):
    out = os.path.join(work, "out")
    p = run(args, args.ranks, ["--output", out, "--set", "materials.jelly.poisson_ratio=0.5"], work)
    if p.returncode == 0 or p.stderr.count("firn: error:") != 1 or "poisson_ratio" not in p.stderr or os.path.exists(out):
        fail("a bad scene on several ranks: expected one message, non-zero exit, nothing written", p)
    print("PASS bad_np")


def check_signal(args, work):
    import signal
    import time
    out = os.path.join(work, "out")
    cmd = firn_run.firn_command(args.firn, args.ranks, [args.scene, "--output", out, "--set", "time.end=1000.0",
                                                       "--set", "output.interval=0.5"])
    p = subprocess.Popen(cmd, cwd=work, env=firn_run.mpi_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    deadline = time.time() + 120
    while not os.path.exists(os.path.join(out, "particles_000002.h5")) and time.time() < deadline:
        time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=120)
    print("$", " ".join(cmd), "-> SIGTERM ->", p.returncode)
    m = re.search(r"stopped by a signal at step (\d+), time ([0-9.e+-]+) s of 1000 s; the last frame is (\d+)", stderr)
    if p.returncode == 0 or not m:
        fail("SIGTERM did not stop the run with its message", subprocess.CompletedProcess(cmd, p.returncode, stdout, stderr))
    frames = firn_frames.list_frames(out)
    c = subprocess.run([sys.executable, os.path.join(HERE, "check_output.py"), out], capture_output=True, text=True)
    if c.returncode != 0 or len(frames) != int(m.group(3)) + 1:
        fail("the output after SIGTERM is incomplete: " + c.stdout + c.stderr)
    last = firn_frames.load_frame(frames[-1].path)
    if last["step"] != int(m.group(1)) or abs(last["time"] - float(m.group(2))) > 1e-8 * float(m.group(2)):
        fail(f"the last frame (step {last['step']}, t {last['time']}) is not the stopping step")
    print("PASS signal:", m.group(0))


def check_progress(args, work):
    out = os.path.join(work, "out")
    p = run(args, args.ranks, ["--output", out, "--set", "time.end=0.01", "--set", "output.progress_seconds=1e-9"],
            work)
    summary = SUMMARY.search(p.stdout)
    lines = re.findall(r"^step (\d+)  t = \S+ / \S+ s  dt = \S+ s  particles (\d+)  wall \S+ s  ETA \S+ s$", p.stdout,
                       re.M)
    if p.returncode != 0 or not summary or not lines:
        fail("no progress lines or no summary line", p)
    total = int(summary.group(2))
    wrong = [(step, n) for step, n in lines if int(n) != total]
    if wrong or len(lines) < 2:
        fail(f"{len(lines)} progress lines; these do not report all {total} particles: {wrong[:5]}", p)
    print(f"PASS progress: {len(lines)} lines, each with all {total} particles")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("check", choices=["output", "blowup", "options", "bad_np", "signal", "progress"])
    ap.add_argument("firn")
    ap.add_argument("scene")
    ap.add_argument("workdir")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--expect-field", action="append", default=[], help="a dataset the frames must have")
    args = ap.parse_args()
    args.scene = os.path.abspath(args.scene)
    shutil.rmtree(args.workdir, ignore_errors=True)
    os.makedirs(args.workdir)
    checks = {"output": check_output, "blowup": check_blowup, "options": check_options, "bad_np": check_bad_np,
              "signal": check_signal, "progress": check_progress}
    checks[args.check](args, args.workdir)


if __name__ == "__main__":
    main()
