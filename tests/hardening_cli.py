#!/usr/bin/env python3
"""Hardening checks through the firn command under mpirun: what a hostile or careless user, or a
full disk, does to a run.

    hardening_cli.py CHECK FIRN WORKDIR [--ranks N]

CHECK is one of:
  write_failure  a write that fails on one rank only (the last; test hook FIRN_TEST_WRITE_FAIL,
                 which fails that rank's part of one dataset after the collective write, as a
                 full disk does) in a particle frame, a grid frame and a checkpoint: every rank
                 stops within seconds (no hang), exit 3, one message naming the file, the
                 dataset and the reason, every earlier frame listed in particles.xmf readable
  setup_signal   SIGTERM during the set-up (a large lattice being seeded) stops the run within
                 a second of it, exit 4, nothing written
  repeat         the scene.toml a run writes, run again, gives the same particles bit for bit
                 (materials written out of alphabetical order; --set overrides applied)
  output_path    --output takes the path literally: backslashes, quotes, spaces, a tab,
                 non-ASCII; an empty --output is an error
  schedule       output.interval = 1e-300 and time.end = 1e300 do not hang the frame schedule
                 (the run answers SIGTERM: exit 4)

Exit status 0 when every check of CHECK passes, 1 otherwise; each failure is printed.
"""
import argparse
import os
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

SMALL = os.path.join(HERE, "scenes", "small_2d.toml")


def firn(args, scene, out, sets=(), extra=(), env=None, timeout=120):
    cmd = [scene] + (["--output", out] if out is not None else [])
    for s in sets:
        cmd += ["--set", s]
    p, wall = firn_run.run(firn_run.firn_command(args.firn, args.ranks, cmd + list(extra)), timeout=timeout,
                           env=firn_run.mpi_env(**(env or {})))
    return p, wall


def readable_frames(out, failures, what):
    """Every frame particles.xmf lists opens and has its particles; returns their count."""
    frames = firn_frames.list_frames(out)
    for f in frames:
        try:
            data = firn_frames.load_frame(f.path)
            if len(data["id"]) != f.particles:
                failures.append(f"{what}: {f.path} has {len(data['id'])} particles, the index says {f.particles}")
        except Exception as e:  # noqa: BLE001 - any failure to read is the finding
            failures.append(f"{what}: {f.path} listed but unreadable: {e}")
    return len(frames)


# ---------------------------------------------------------------- write_failure
def check_write_failure(args, work, failures):
    last = args.ranks - 1
    cases = [
        ("particle frame", "particles_000003.h5:/particles/J", 3),
        ("grid frame", "grid_000002.h5:/grid/velocity", 3),  # its particle frame 2 is complete
        ("checkpoint", "checkpoint_000062.h5:/particles/F", 2),
    ]
    for what, dataset, frames_left in cases:
        out = os.path.join(work, what.replace(" ", "_"))
        try:
            p, wall = firn(args, SMALL, out, ["output.grid=true", "output.checkpoint_interval=0.03"],
                           env={"FIRN_TEST_WRITE_FAIL": f"{last}:{dataset}"}, timeout=60)
        except subprocess.TimeoutExpired:
            failures.append(f"{what}: the run hung after a write failed on rank {last} (killed after 60 s)")
            continue
        errors = [line for line in p.stderr.splitlines() if line.startswith("firn:")]
        print(f"{what}: exit {p.returncode} after {wall:.1f} s: {errors}")
        if p.returncode != 3:
            failures.append(f"{what}: exit status {p.returncode}, expected 3")
        expected = f"{os.path.join(out, dataset)}: H5Dwrite failed (No space left on device"
        if len(errors) != 1 or expected not in errors[0] or f"(on rank {last})" not in errors[0]:
            failures.append(f"{what}: expected one message with '{expected}' (on rank {last}), got {errors}")
        if wall > 30:
            failures.append(f"{what}: {wall:.1f} s to stop")
        n = readable_frames(out, failures, what)
        if n != frames_left:
            failures.append(f"{what}: particles.xmf lists {n} frames, expected the {frames_left} written before")
        if any(f.endswith(".tmp") for f in os.listdir(out)):
            failures.append(f"{what}: a temporary file is left: {sorted(os.listdir(out))}")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("check", choices=[n[len("check_"):] for n in globals() if n.startswith("check_")])
    parser.add_argument("firn")
    parser.add_argument("workdir")
    parser.add_argument("--ranks", type=int, default=2)
    args = parser.parse_args()
    shutil.rmtree(args.workdir, ignore_errors=True)
    os.makedirs(args.workdir)
    failures = []
    globals()["check_" + args.check](args, args.workdir, failures)
    for f in failures:
        print("FAIL:", f)
    print("PASS" if not failures else f"{len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
