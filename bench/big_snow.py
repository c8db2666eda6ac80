#!/usr/bin/env python3
"""How many particles fit on this machine: bench/snow_large.toml (a 3-D snow block, 8 particles
per cell) on N ranks, a few fixed steps, its first and last frame and one checkpoint.

Prints, per run: the particles, the peak resident memory of every rank (GNU time or a Python
wrapper, as bench/run_bench.py), bytes per particle for the whole job, `--check`'s estimate per
rank and its ratio to the measured largest rank (target: within 10 %), seconds per step, and
the time of the frames and of the checkpoint (`-log_view`'s FirnOutput and FirnCheckpoint). The
output is checked: two frame files and one checkpoint holding every particle.

Then it asks for a scene that does not fit (domain.cell_size scaled so that the estimate is
twice the machine's available memory): Firn must refuse it with exit 1, a message naming the
estimate and the memory available, within seconds, having written nothing.

    python3 bench/big_snow.py --build build                    # 53 M particles, 2 ranks
    python3 bench/big_snow.py --build build --cell-size 0.01   # 6.6 M, a quick calibration

The last line is machine-readable: `big_snow: particles=... ranks=... peak_rank_max_mib=...
peak_total_gib=... bytes_per_particle=... estimate_rank_mib=... estimate_over_measured=...
seconds_per_step=... frames_seconds=... checkpoint_seconds=... refused=yes|no`.
Exit 0 when the runs behaved (the figures are measurements, not pass/fail), 1 when a run failed.
"""
import argparse
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from run_bench import RunFailed, read_rss, rss_prefix, run  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SCENE = os.path.join(HERE, "snow_large.toml")


def available_bytes():
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return 0


def mpirun(args, n):
    return shlex.split(args.mpirun) + ["-n", str(n)]


def estimate(args, firn, overrides):
    """--check's per-rank estimate in MiB and the particle count (it builds the particles)."""
    out, _ = run(mpirun(args, args.ranks) + [firn, SCENE] + overrides + ["--check"], args.timeout)
    m = re.search(r"estimated memory .*?, ([\d.]+) MiB per rank on (\d+) rank", out)
    p = re.search(r"particles (\d+),", out)
    if not m or not p:
        raise RunFailed("no estimate in --check's output:\n" + out)
    return float(m.group(1)), int(p.group(1))


def event_seconds(log_view, name):
    m = re.search(r"^%s\s+\d+ \S+ (\S+)" % name, log_view, re.M)
    return float(m.group(1)) if m else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default="build")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--cell-size", type=float, default=0.005, help="domain.cell_size (0.005: 53.2 M particles)")
    ap.add_argument("--output", help="output directory (default: a temporary one, removed after)")
    ap.add_argument("--mpirun", default="mpirun --allow-run-as-root --oversubscribe --bind-to none")
    ap.add_argument("--timeout", type=float, default=3600)
    ap.add_argument("--skip-refusal", action="store_true")
    args = ap.parse_args()
    firn = os.path.join(args.build, "firn")
    if not os.access(firn, os.X_OK):
        sys.exit("big_snow: no %s (build the target firn first)" % firn)
    overrides = ["--set", "domain.cell_size=%r" % args.cell_size]

    est_mib, particles = estimate(args, firn, overrides)
    print("particles %d on %d ranks, --check estimates %.0f MiB per rank, %.1f GiB available"
          % (particles, args.ranks, est_mib, available_bytes() / 2**30), flush=True)

    tmp = tempfile.mkdtemp(prefix="firn-bigsnow-")
    out_dir = args.output or os.path.join(tmp, "out")
    try:
        rank = "${OMPI_COMM_WORLD_RANK:-${PMI_RANK:-$$}}"
        words = ['"%s/rss.%s"' % (tmp, rank) if w == "@@FILE@@" else shlex.quote(w) for w in rss_prefix("@@FILE@@")]
        cmd = mpirun(args, args.ranks) + ["sh", "-c", " ".join(words) + ' "$@"', "sh", firn, SCENE] + overrides
        cmd += ["--output", out_dir, "-log_view"]
        out, wall = run(cmd, args.timeout)
        m = re.search(r"summary: steps=(\d+) particles=(\d+) stepping_seconds=(\S+)", out)
        if not m:
            raise RunFailed("no summary line:\n" + out[-3000:])
        steps, n, stepping = int(m.group(1)), int(m.group(2)), float(m.group(3))
        if n != particles:
            raise RunFailed("the run ended with %d particles, --check counted %d" % (n, particles))
        rss = [read_rss(os.path.join(tmp, f))[0] for f in sorted(os.listdir(tmp)) if f.startswith("rss.")]
        frames = sorted(f for f in os.listdir(out_dir) if re.match(r"particles_\d+\.h5$", f))
        checkpoints = sorted(f for f in os.listdir(out_dir) if re.match(r"checkpoint_\d+\.h5$", f))
        if len(frames) != 2 or len(checkpoints) != 1:
            raise RunFailed("expected 2 frames and 1 checkpoint, found %s %s" % (frames, checkpoints))
        try:
            import h5py
            for name in frames[-1:] + checkpoints:
                with h5py.File(os.path.join(out_dir, name), "r") as f:
                    if int(f.attrs["particles"]) != n:
                        raise RunFailed("%s holds %d particles, not %d" % (name, int(f.attrs["particles"]), n))
        except ImportError:
            print("(h5py missing: the files' particle counts are not checked)")
        sizes = {name: os.path.getsize(os.path.join(out_dir, name)) for name in frames + checkpoints}
    finally:
        if not args.output:
            shutil.rmtree(tmp, ignore_errors=True)

    peak_max = max(rss) * 1024.0
    total = sum(rss) * 1024.0
    print("wall %.1f s, %d steps, %.2f s per step; peak RSS per rank %s MiB (total %.2f GiB, %.0f B/particle)"
          % (wall, steps, stepping / steps, ", ".join("%.0f" % (k / 1024) for k in rss), total / 2**30, total / n))
    print("frames %.1f s (2 x %.2f GiB), checkpoint %.1f s (%.2f GiB)"
          % (event_seconds(out, "FirnOutput"), sizes[frames[-1]] / 2**30, event_seconds(out, "FirnCheckpoint"),
             sizes[checkpoints[0]] / 2**30))
    ratio = est_mib * 2**20 / peak_max
    print("--check estimate / measured largest rank: %.3f (target 0.9 .. 1.1: %s)"
          % (ratio, "MET" if 0.9 <= ratio <= 1.1 else "MISSED"))

    refused = "skipped"
    if not args.skip_refusal:
        # The cell that makes the particles' memory twice what is available: particles ~ 1 / dx^3.
        # The box is 1 m: a whole number of cells.
        big_cell = 1.0 / math.ceil(1.0 / (args.cell_size * (est_mib * 2**20 * args.ranks / (2 * available_bytes())) ** (1 / 3)))
        big_dir = os.path.join(tempfile.mkdtemp(prefix="firn-bigsnow-refused-"), "out")
        t0 = time.monotonic()
        p = subprocess.run(mpirun(args, args.ranks) + [firn, SCENE, "--set", "domain.cell_size=%r" % big_cell,
                                                       "--output", big_dir],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
        seconds = time.monotonic() - t0
        written = os.path.exists(big_dir)
        shutil.rmtree(os.path.dirname(big_dir), ignore_errors=True)
        message = next((line for line in p.stdout.splitlines() if "the run needs about" in line), "")
        ok = p.returncode != 0 and message and not written and seconds < 60
        refused = "yes" if ok else "no"
        print("cell_size %.5g: exit %d after %.1f s, output %s; %s"
              % (big_cell, p.returncode, seconds, "written" if written else "not created", message or p.stdout[-500:]))

    print("big_snow: particles=%d ranks=%d peak_rank_max_mib=%.0f peak_total_gib=%.2f bytes_per_particle=%.0f "
          "estimate_rank_mib=%.0f estimate_over_measured=%.3f seconds_per_step=%.2f frames_seconds=%.1f "
          "checkpoint_seconds=%.1f refused=%s"
          % (n, args.ranks, peak_max / 2**20, total / 2**30, total / n, est_mib, ratio, stepping / steps,
             event_seconds(out, "FirnOutput"), event_seconds(out, "FirnCheckpoint"), refused))


if __name__ == "__main__":
    try:
        main()
    except RunFailed as e:
        print("big_snow: FAILED: %s" % e)
        sys.exit(1)
