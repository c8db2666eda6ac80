#!/usr/bin/env python3
"""Firn benchmark: throughput and memory of Firn against a plain serial MLS-MPM loop.

Runs, interleaved so that machine noise hits every configuration alike, N times each:
  refmpm   the plain serial reference loop (bench/refmpm.cpp, built with -O3 -march=native)
  firn-1   Firn on 1 MPI rank
  firn-2   Firn on 2 MPI ranks
  baseline Firn on 1 rank on a tiny grid (8^3 cells, 512 particles): the library footprint
           (MPI + PETSc + HDF5 + executable) that is paid whatever the problem size
  firn-nh  (--model other than neohookean) Firn on 1 rank on the Neo-Hookean cube: the model's
           cost over Neo-Hookean in Firn itself (refmpm has Neo-Hookean only; firn-1 is compared
           with its Neo-Hookean figure)
  firn-T   (--transfers T,...) firn-1 with physics.transfer = T (apic, flip, pic)
The compaction models (snow_compaction, sand_compaction) run refmpm, firn-1, firn-2 and firn-nh
only, and print the share of particle-steps whose return mapping yielded.
and prints medians of particle-steps per second, the ratios against the targets, and the peak
memory per particle. It is a measurement, not a test: it exits 0 when targets are missed (and
says MISSED), and non-zero only when a program fails to build or run.

Usage: python3 bench/run_bench.py --build build [--repeats 3] [--grid 64] [--steps 30]
                                   [--model neohookean|snow|snow_compaction|sand_compaction]
                                   [--transfers apic,flip] [--refmpm-src FILE]
Standard library only.
"""
import argparse
import datetime
import math
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

try:
    import tomllib  # Python >= 3.11
except ImportError:  # pragma: no cover
    tomllib = None

HERE = os.path.dirname(os.path.abspath(__file__))
# The yardstick lives next to this script, so the benchmark needs nothing outside the repository.
DEFAULT_REFMPM_SRC = os.path.join(HERE, "refmpm.cpp")

# --model NAME -> (refmpm model argument, Firn scene file in bench/). refmpm has no snow model:
# with --model snow, Firn runs the cube in snow (bench/snow_cube.toml: the same rho, E, nu, so
# the same dt) and is compared with refmpm's Neo-Hookean figure; Firn's Neo-Hookean cube runs
# too ("firn-nh"), interleaved, for the snow / Neo-Hookean cost ratio of Firn itself.
MODELS = {
    "neohookean": ("neohookean", "neohookean_cube.toml"),
    "snow": ("neohookean", "snow_cube.toml"),
    # Squeezed blocks where most particle-steps yield (the plastic path, not only its test).
    "snow_compaction": ("neohookean", "snow_compaction.toml"),
    "sand_compaction": ("neohookean", "sand_compaction.toml"),
}
COMPACTION = ("snow_compaction", "sand_compaction")
# The compaction scenes must yield on at least this share of the particle-steps to measure the
# plastic path (the target of the "Speed and scale" issue).
YIELD_SHARE_TARGET = 0.30

# firn-1 / refmpm target per model: Neo-Hookean against Neo-Hookean >= 2.5 (aim 3.0, the
# "Speed and scale" issue; 1.5 before); the plastic models against refmpm's Neo-Hookean >= 1.0
# (issue #3).
FIRN1_TARGET = {"neohookean": (2.5, "aim 3.0"), "snow": (1.0, "snow vs refmpm's Neo-Hookean"),
                "snow_compaction": (1.0, "clamping snow vs refmpm's Neo-Hookean"),
                "sand_compaction": (1.0, "yielding sand vs refmpm's Neo-Hookean")}

NEOHOOKEAN_AIM = 3.0  # firn-1 / refmpm on the Neo-Hookean cube

TARGETS = {
    "firn1_over_refmpm": (">=", 2.5, "aim 3.0"),
    "firn2_over_firn1": (">=", 1.9, ""),
    "bytes_per_particle": ("<=", 300.0, ""),
}

# Each measured process runs under a wrapper writing "peak_RSS_kB wall_s user_s sys_s" to a file:
# GNU time when installed, else this Python wrapper (ru_maxrss of RUSAGE_CHILDREN is the largest
# RSS of any waited-for descendant, in kB on Linux).
PY_RSS_WRAPPER = (
    "import resource,subprocess,sys,time\n"
    "t=time.monotonic();r=subprocess.call(sys.argv[2:]);t=time.monotonic()-t\n"
    "u=resource.getrusage(resource.RUSAGE_CHILDREN)\n"
    "open(sys.argv[1],'w').write('%d %.2f %.2f %.2f\\n'%(u.ru_maxrss,t,u.ru_utime,u.ru_stime))\n"
    "sys.exit(r)\n"
)


class RunFailed(Exception):
    pass


def log(msg=""):
    print(msg, flush=True)


# --- machine ------------------------------------------------------------------------------

def machine_info():
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:
        nproc = os.cpu_count() or 0
    return {"nproc": nproc, "cpu": cpu, "host": os.uname().nodename}


def cpu_busy(interval=1.0):
    """Fraction of all CPUs busy over `interval` seconds, from /proc/stat."""
    def sample():
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        idle = v[3] + (v[4] if len(v) > 4 else 0)
        return sum(v), idle
    t0, i0 = sample()
    time.sleep(interval)
    t1, i1 = sample()
    return 1.0 - (i1 - i0) / max(1, t1 - t0)


def wait_idle(limit_s, threshold=0.2):
    """Wait up to limit_s seconds for the machine to be nearly idle (shared machines)."""
    if limit_s <= 0:
        return None
    t0 = time.monotonic()
    busy = cpu_busy()
    while busy > threshold and time.monotonic() - t0 < limit_s:
        time.sleep(4)
        busy = cpu_busy()
    return busy


def loadavg():
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "?"


# --- memory measurement -------------------------------------------------------------------

def rss_prefix(out_file):
    """Command prefix that writes the peak RSS in kB of the wrapped command to out_file."""
    gnu_time = "/usr/bin/time"
    if os.access(gnu_time, os.X_OK):
        return [gnu_time, "-f", "%M %e %U %S", "-o", out_file]
    return [sys.executable, "-c", PY_RSS_WRAPPER, out_file]


def read_rss(path):
    """(peak RSS kB, wall s, cpu s = user + sys) from the wrapper's file."""
    # GNU time prepends "Command exited with non-zero status N" on failure: take the last line.
    with open(path) as f:
        rows = re.findall(r"^\s*(\d+) ([\d.]+) ([\d.]+) ([\d.]+)\s*$", f.read(), re.M)
    if not rows:
        raise RunFailed("no RSS figure in " + path)
    kb, wall, user, sys_ = rows[-1]
    return int(kb), float(wall), float(user) + float(sys_)


# --- scene --------------------------------------------------------------------------------

def scene_parameters(scene_path, grid, steps):
    """cell_size, dt, end for --grid/--steps: dt = 0.3 dx / c, c the P-wave speed of the material."""
    E, nu, rho, lo, hi = 1e5, 0.3, 1000.0, 0.0, 1.0
    if tomllib is not None:
        with open(scene_path, "rb") as f:
            doc = tomllib.load(f)
        mat = next(iter(doc["materials"].values()))
        E = float(mat.get("youngs_modulus", E))
        nu = float(mat.get("poisson_ratio", nu))
        rho = float(mat.get("density", rho))
        lo = float(doc["domain"]["lower"][0])
        hi = float(doc["domain"]["upper"][0])
    mu = E / (2 * (1 + nu))
    la = E * nu / ((1 + nu) * (1 - 2 * nu))
    c = math.sqrt((la + 2 * mu) / rho)
    dx = (hi - lo) / grid
    dt = 0.3 * dx / c
    return dx, dt, steps * dt


# --- runs ---------------------------------------------------------------------------------

def run(cmd, timeout, env=None):
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           timeout=timeout, env=env)
    except subprocess.TimeoutExpired as e:
        raise RunFailed("timed out after %g s: %s" % (timeout, shlex.join(cmd))) from e
    wall = time.monotonic() - t0
    if p.returncode != 0:
        tail = "\n".join(p.stdout.splitlines()[-25:])
        raise RunFailed("exit status %d: %s\n%s" % (p.returncode, shlex.join(cmd), tail))
    return p.stdout, wall


def build_refmpm(src, build_dir, cxx):
    exe = os.path.join(build_dir, "refmpm")
    cmd = [cxx, "-O3", "-march=native", "-std=c++17", "-o", exe, os.path.abspath(src)]
    # The build command (source path included) is kept next to the executable: a newer source or
    # another --refmpm-src / --cxx rebuilds it, so the figures are never those of a stale binary.
    stamp = exe + ".cmd"
    try:
        with open(stamp) as f:
            same_cmd = f.read() == shlex.join(cmd)
    except OSError:
        same_cmd = False
    if same_cmd and os.path.exists(exe) and os.path.getmtime(exe) >= os.path.getmtime(src):
        return exe
    os.makedirs(build_dir, exist_ok=True)
    log("building refmpm: " + shlex.join(cmd))
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if p.returncode != 0:
        raise RunFailed("refmpm build failed: %s\n%s" % (shlex.join(cmd), p.stdout))
    with open(stamp, "w") as f:
        f.write(shlex.join(cmd))
    return exe


def run_refmpm(exe, model, grid, steps, timeout):
    tmp = tempfile.mkdtemp(prefix="firn-bench-ref-")
    try:
        rss_file = os.path.join(tmp, "rss")
        out, wall = run(rss_prefix(rss_file) + [exe, model, str(grid), str(steps)], timeout)
        m = re.search(r"particle_steps_per_s=(\S+)", out)
        n = re.search(r"particles=(\d+)", out)
        if not m or not n:
            raise RunFailed("refmpm printed no particle_steps_per_s:\n" + out)
        kb, pwall, cpu = read_rss(rss_file)
        return {"ps": float(m.group(1)), "particles": int(n.group(1)), "rss_kB": kb, "wall": wall,
                "cpu_share": cpu / pwall if pwall > 0 else float("nan")}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def firn_command(args, firn, scene, np_, overrides, rss_dir, out_dir, extra=()):
    """mpirun ... sh -c 'WRAPPER rss_dir/rss.<rank> "$@"' sh firn scene --set ... --output out_dir"""
    rank = "${OMPI_COMM_WORLD_RANK:-${PMI_RANK:-$$}}"
    words = []
    for w in rss_prefix("@@FILE@@"):  # each rank runs under its own RSS wrapper
        words.append('"%s/rss.%s"' % (rss_dir, rank) if w == "@@FILE@@" else shlex.quote(w))
    shell = " ".join(words) + ' "$@"'
    cmd = shlex.split(args.mpirun) + ["-n", str(np_), "sh", "-c", shell, "sh", firn, scene]
    for o in overrides:
        cmd += ["--set", o]
    cmd += ["--output", out_dir]
    cmd += list(extra)
    return cmd


def run_firn(args, firn, scene, np_, overrides, timeout, extra=(), inspect=None):
    """One Firn run in a fresh temporary directory (args.mpirun, args.keep): the summary line's
    figures, peak RSS and CPU share. `extra`: more words after --output (PETSc options);
    `inspect(out_dir, stdout)`: a dict merged into the result, read before the directory goes."""
    tmp = tempfile.mkdtemp(prefix="firn-bench-")
    try:
        out_dir = os.path.join(tmp, "out")
        cmd = firn_command(args, firn, scene, np_, overrides, tmp, out_dir, extra)
        out, wall = run(cmd, timeout)
        m = re.search(r"summary: steps=(\d+) particles=(\d+) stepping_seconds=(\S+) "
                      r"particle_steps_per_second=(\S+)", out)
        if not m:
            raise RunFailed("no summary line from: %s\n%s" % (shlex.join(cmd), out[-3000:]))
        ranks = [read_rss(os.path.join(tmp, f)) for f in sorted(os.listdir(tmp)) if f.startswith("rss.")]
        if len(ranks) != np_:
            raise RunFailed("expected %d RSS figures, got %d" % (np_, len(ranks)))
        rss = [r[0] for r in ranks]
        # CPU share: CPU seconds / wall seconds per rank (1.0 = the rank had a core to itself).
        share = statistics.mean(r[2] / r[1] for r in ranks if r[1] > 0)
        result = {"steps": int(m.group(1)), "particles": int(m.group(2)), "seconds": float(m.group(3)),
                  "ps": float(m.group(4)), "rss_kB": max(rss), "rss_sum_kB": sum(rss), "wall": wall,
                  "cpu_share": share, "cmd": cmd}
        # Plastic scenes: the share of particle-steps whose return mapping yielded.
        y = re.search(r"^summary: .* yielded_particle_steps=(\d+)", out, re.M)
        if y:
            result["yielded_share"] = int(y.group(1)) / max(1, result["steps"] * result["particles"])
        if inspect is not None:
            result.update(inspect(out_dir, out))
        return result
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            log("  kept " + tmp)


def run_interleaved(configs, repeats, wait_idle_s, describe, width=8):
    """Run every (name, fn) of configs `repeats` times, interleaved, the order rotated each
    repeat so no configuration always runs right after another; a configuration that fails once
    is not run again. Returns ({name: [results]}, {name: failure message}); prints one line a run
    (describe(result) after the name)."""
    results = {name: [] for name, _ in configs}
    failures = {}
    for rep in range(repeats):
        log("repeat %d/%d, load average %s" % (rep + 1, repeats, loadavg()))
        order = configs[rep % len(configs):] + configs[:rep % len(configs)]
        for name, fn in order:
            if name in failures:
                continue
            busy = wait_idle(wait_idle_s)
            if busy is not None and busy > 0.2:
                log("  (machine still %.0f%% busy after waiting %g s)" % (100 * busy, wait_idle_s))
            try:
                r = fn()
            except RunFailed as e:
                failures[name] = str(e)
                log("[%d/%d] %-*s FAILED: %s" % (rep + 1, repeats, width, name, e))
                continue
            results[name].append(r)
            log("[%d/%d] %-*s %s" % (rep + 1, repeats, width, name, describe(r)))
    return results, failures


# --- report -------------------------------------------------------------------------------

def med(rows, key):
    vals = [r[key] for r in rows]
    return statistics.median(vals) if vals else float("nan")


def spread(rows, key):
    vals = [r[key] for r in rows]
    return (min(vals), max(vals)) if vals else (float("nan"), float("nan"))


def verdict(name, value):
    op, limit, _ = TARGETS[name]
    if value != value:  # nan
        return "n/a"
    ok = value >= limit if op == ">=" else value <= limit
    return "MET" if ok else "MISSED"


def add_run_options(ap, timeout):
    """The options run_firn and run_interleaved read: --mpirun, --timeout, --keep, --wait-idle."""
    ap.add_argument("--mpirun", default="mpirun --allow-run-as-root --oversubscribe --bind-to none",
                    help="MPI launcher and its flags")
    ap.add_argument("--timeout", type=float, default=timeout, help="seconds per run (default %g)" % timeout)
    ap.add_argument("--keep", action="store_true", help="keep each run's temporary output directory")
    ap.add_argument("--wait-idle", type=float, default=0, metavar="SECONDS",
                    help="before each run wait up to SECONDS for the CPUs to be < 20%% busy (default 0: don't)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", required=True, help="build directory holding the firn executable")
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration (default 3)")
    ap.add_argument("--grid", type=int, default=64, help="cells per axis (default 64)")
    ap.add_argument("--steps", type=int, default=30, help="time steps (default 30)")
    ap.add_argument("--model", default="neohookean", choices=sorted(MODELS), help="material model")
    ap.add_argument("--scene", help="Firn scene (default bench/<model>_cube.toml)")
    ap.add_argument("--transfers", default="", metavar="LIST",
                    help="more firn-1 runs with these physics.transfer values, e.g. apic,flip")
    ap.add_argument("--refmpm-src", default=DEFAULT_REFMPM_SRC,
                    help="reference loop source (default bench/refmpm.cpp)")
    ap.add_argument("--cxx", default="g++", help="compiler for refmpm (default g++)")
    add_run_options(ap, timeout=3600)
    args = ap.parse_args()
    if args.repeats < 1 or args.grid < 4 or args.steps < 1:
        ap.error("--repeats >= 1, --grid >= 4, --steps >= 1")

    extra_transfers = [t for t in args.transfers.split(",") if t]
    for t in extra_transfers:
        if t not in ("mls", "apic", "pic", "flip"):
            ap.error("--transfers: unknown transfer %r (mls, apic, pic, flip)" % t)
    compaction = args.model in COMPACTION
    ref_model, scene_name = MODELS[args.model]
    TARGETS["firn1_over_refmpm"] = (">=",) + FIRN1_TARGET[args.model]
    nh_scene = os.path.join(HERE, MODELS["neohookean"][1]) if args.model != "neohookean" else None
    scene = os.path.abspath(args.scene or os.path.join(HERE, scene_name))
    build = os.path.abspath(args.build)
    firn = os.path.join(build, "firn")
    if not os.access(firn, os.X_OK):
        log("bench: error: no firn executable at %s (build it: cmake --build %s --target firn)" % (firn, build))
        return 2

    mach = machine_info()
    log("Firn benchmark  %s" % datetime.datetime.now().isoformat(timespec="seconds"))
    log("machine: host=%s nproc=%d cpu=%s load=%s" % (mach["host"], mach["nproc"], mach["cpu"], loadavg()))
    if mach["nproc"] < 2:
        log("note: fewer than 2 cores: firn-2 shares one core, its ratio means little")

    if not os.path.isfile(args.refmpm_src):
        log("bench: error: no reference loop source at %s" % args.refmpm_src)
        return 2
    try:
        refmpm = build_refmpm(args.refmpm_src, build, args.cxx)
    except RunFailed as e:
        log("bench: error: %s" % e)
        return 2

    dx, dt, end = scene_parameters(scene, args.grid, args.steps)
    # "No output", as refmpm: output.enabled = false writes no file at all.
    overrides = ["domain.cell_size=%r" % dx, "time.dt=%r" % dt, "time.end=%r" % end, "output.enabled=false"]
    # Grid footprint: the same grid with a body of 2^3 cells: what the particles add is C below.
    grid_overrides = overrides + ["bodies.0.upper=[0.28125,0.28125,0.28125]"]
    # Library footprint: same scene and steps on a tiny grid of 8^3 cells (512 particles).
    base_dx, _, _ = scene_parameters(scene, 8, args.steps)
    base_overrides = ["domain.cell_size=%r" % base_dx, "time.dt=%r" % dt, "time.end=%r" % end,
                      "output.enabled=false"]
    log("scene: %s  grid=%d^3 dx=%r dt=%r steps=%d repeats=%d" % (scene, args.grid, dx, dt, args.steps,
                                                                  args.repeats))
    log("firn: %s" % firn)
    log("refmpm: %s %s %d %d" % (refmpm, ref_model, args.grid, args.steps))
    log()

    configs = [
        ("refmpm", lambda: run_refmpm(refmpm, ref_model, args.grid, args.steps, args.timeout)),
        ("firn-1", lambda: run_firn(args, firn, scene, 1, overrides, args.timeout)),
        ("firn-2", lambda: run_firn(args, firn, scene, 2, overrides, args.timeout)),
    ]
    if not compaction:  # the memory and kernel figures: the same for every model
        configs += [
            ("baseline", lambda: run_firn(args, firn, scene, 1, base_overrides, args.timeout)),
            ("gridbase", lambda: run_firn(args, firn, scene, 1, grid_overrides, args.timeout)),
            # The cubic B-spline (physics.kernel = "cubic"): 4^3 nodes per particle instead of 3^3.
            ("firn-cubic", lambda: run_firn(args, firn, scene, 1, overrides + ['physics.kernel="cubic"'],
                                            args.timeout)),
        ]
    for t in extra_transfers:
        configs.append(("firn-" + t, lambda t=t: run_firn(args, firn, scene, 1,
                                                          overrides + ['physics.transfer="%s"' % t], args.timeout)))
    if nh_scene:  # the same grid and dt (same rho, E, nu) with Firn's Neo-Hookean cube
        configs.append(("firn-nh", lambda: run_firn(args, firn, nh_scene, 1, overrides, args.timeout)))
    def describe(r):
        extra = ""
        if "steps" in r:
            extra = " steps=%d stepping=%.3fs" % (r["steps"], r["seconds"])
        return "%.4e particle-steps/s  particles=%d  peak RSS %d kB/rank%s  wall %.1fs  cpu %.0f%%" % (
            r["ps"], r["particles"], r["rss_kB"], extra, r["wall"], 100 * r["cpu_share"])

    results, failures = run_interleaved(configs, args.repeats, args.wait_idle, describe)

    ref, f1, f2, base, gbase = (results.get(k, []) for k in ("refmpm", "firn-1", "firn-2", "baseline", "gridbase"))
    fnh = results.get("firn-nh", [])
    fcubic = results.get("firn-cubic", [])
    ftransfer = {t: results.get("firn-" + t, []) for t in extra_transfers}
    log()
    log("load after: %s" % loadavg())
    # Sanity: the same problem.
    for name, rows in (("firn-1", f1), ("firn-2", f2)):
        for r in rows:
            if r["steps"] != args.steps:
                log("WARNING: %s ran %d steps, not %d (check time.end)" % (name, r["steps"], args.steps))
                break
    if ref and f1 and ref[0]["particles"] != f1[0]["particles"]:
        log("WARNING: particle counts differ: refmpm %d, firn %d" % (ref[0]["particles"], f1[0]["particles"]))

    nan = float("nan")
    ref_ps, f1_ps, f2_ps = med(ref, "ps"), med(f1, "ps"), med(f2, "ps")
    r1 = f1_ps / ref_ps if ref and f1 else nan
    r2 = f2_ps / f1_ps if f1 and f2 else nan
    particles = f1[0]["particles"] if f1 else (ref[0]["particles"] if ref else 0)
    f1_rss = med(f1, "rss_kB")
    base_rss = med(base, "rss_kB")
    bpp_total = f1_rss * 1024 / particles if f1 else nan
    bpp_above = (f1_rss - base_rss) * 1024 / particles if f1 and base else nan
    gbase_rss = med(gbase, "rss_kB")
    bpp_particles = (f1_rss - gbase_rss) * 1024 / particles if f1 and gbase else nan
    ref_bpp = med(ref, "rss_kB") * 1024 / ref[0]["particles"] if ref else nan

    log()
    log("Results (median of %d; min..max in brackets), model=%s grid=%d^3 particles=%d steps=%d"
        % (args.repeats, args.model, args.grid, particles, args.steps))
    log("%-34s %14s  %s" % ("quantity", "median", "range / target"))
    for label, rows in (("refmpm particle-steps/s", ref), ("firn-1 particle-steps/s", f1),
                        ("firn-2 particle-steps/s", f2)):
        lo, hi = spread(rows, "ps")
        log("%-34s %14.4e  [%.4e .. %.4e]" % (label, med(rows, "ps"), lo, hi))
    for label, rows in (("firn-1 stepping seconds", f1), ("firn-2 stepping seconds", f2)):
        lo, hi = spread(rows, "seconds")
        log("%-34s %14.3f  [%.3f .. %.3f]" % (label, med(rows, "seconds"), lo, hi))
    t1, aim1 = FIRN1_TARGET[args.model]
    log("%-34s %14.3f  target >= %g (%s): %s%s" % ("ratio firn-1 / refmpm", r1, t1, aim1, verdict("firn1_over_refmpm", r1),
                                                 " (aim reached)" if args.model == "neohookean" and r1 >= NEOHOOKEAN_AIM else ""))
    nh_cost = nan
    if fnh and f1:
        # Cost per particle-step of this model over Firn's Neo-Hookean one: best of N of each
        # (the least disturbed runs), and the medians.
        nh_cost = max(r["ps"] for r in fnh) / max(r["ps"] for r in f1)
        lo, hi = spread(fnh, "ps")
        log("%-34s %14.4e  [%.4e .. %.4e]" % ("firn-nh particle-steps/s", med(fnh, "ps"), lo, hi))
        log("%-34s %14.3f  (best of %d each; medians: %.3f; issue #3 budget <= 1.2)" % (
            "cost %s / neo-hookean (firn-1)" % args.model, nh_cost, len(f1), med(fnh, "ps") / med(f1, "ps")))
    log("%-34s %14.3f  target >= %g: %s" % ("ratio firn-2 / firn-1", r2, TARGETS["firn2_over_firn1"][1],
                                            verdict("firn2_over_firn1", r2)))
    for t, rows in ftransfer.items():
        if rows and ref:
            lo, hi = spread(rows, "ps")
            log("%-34s %14.4e  [%.4e .. %.4e]" % ("firn-%s particle-steps/s" % t, med(rows, "ps"), lo, hi))
            log("%-34s %14.3f  (firn-1 with physics.transfer = \"%s\")" % (
                "ratio firn-%s / refmpm" % t, med(rows, "ps") / ref_ps, t))
    share = nan
    if compaction and f1:
        share = med(f1, "yielded_share")
        log("%-34s %14.3f  target >= %g: %s (particle-steps whose return mapping yielded)" % (
            "yield share firn-1", share, YIELD_SHARE_TARGET, "MET" if share >= YIELD_SHARE_TARGET else "MISSED"))
    if fcubic and f1:
        lo, hi = spread(fcubic, "ps")
        log("%-34s %14.4e  [%.4e .. %.4e]" % ("firn-cubic particle-steps/s", med(fcubic, "ps"), lo, hi))
        log("%-34s %14.3f  (cost of the cubic kernel per particle-step: 64/27 = 2.37 nodes)" % (
            "ratio firn-1 quadratic / cubic", f1_ps / med(fcubic, "ps")))
    if not compaction:  # the memory figures (not measured in the compaction runs)
        log("%-34s %14.0f" % ("peak RSS firn-1 (kB)", f1_rss))
        log("%-34s %14.0f  (max over ranks; sum of ranks %.0f kB)" % ("peak RSS firn-2 per rank (kB)", med(f2, "rss_kB"),
                                                                      med(f2, "rss_sum_kB")))
        log("%-34s %14.0f  (firn-1, 8^3 cells, %d particles)" % ("baseline RSS (kB)", base_rss,
                                                                 base[0]["particles"] if base else 0))
        log("%-34s %14.0f  (refmpm, for comparison: %.0f bytes/particle)" % ("peak RSS refmpm (kB)", med(ref, "rss_kB"),
                                                                             ref_bpp))
        log("%-34s %14.1f  target <= 300: %s" % ("bytes/particle A (total)", bpp_total,
                                                 verdict("bytes_per_particle", bpp_total)))
        log("%-34s %14.1f  target <= 300: %s" % ("bytes/particle B (above baseline)", bpp_above,
                                                 verdict("bytes_per_particle", bpp_above)))
        log("%-34s %14.1f  target <= 300: %s" % ("bytes/particle C (particles only)", bpp_particles,
                                                 verdict("bytes_per_particle", bpp_particles)))
        log("  A = peak RSS of firn on 1 rank / particles (everything: libraries, grid, particles)")
        log("  B = (peak RSS - baseline RSS) / particles, baseline = firn on 1 rank on an 8^3-cell grid with")
        log("      %d particles (the MPI+PETSc+HDF5 footprint); B still includes the %d^3 grid" %
            (base[0]["particles"] if base else 0, args.grid))
        log("  C = (peak RSS - RSS of the same %d^3 grid with %d particles) / particles: the particles' own" %
            (args.grid, gbase[0]["particles"] if gbase else 0))
        log("      peak memory (state, sort and migration buffers), independent of the domain size")
    # CPU share = CPU s / wall s of a process (1.0: it had a core to itself). refmpm is pure
    # compute (about 0.99 on an idle machine); Firn waits on MPI start-up and frame I/O (about 0.9).
    starved = [(name, i + 1) for name, rows, floor in (("refmpm", ref, 0.9), ("firn-1", f1, 0.75), ("firn-2", f2, 0.75))
               for i, r in enumerate(rows) if r["cpu_share"] < floor]
    for name, rows in (("refmpm", ref), ("firn-1", f1), ("firn-2", f2)):
        if rows:
            log("  cpu share %-7s median %.2f (CPU s / wall s per process and rank)" % (name, med(rows, "cpu_share")))
    if starved:
        log("  the machine was busy during %d run(s) (%s): the ranges are wide"
            % (len(starved), ", ".join("%s #%d" % s for s in starved)))
        floors = {"refmpm": 0.9, "firn-1": 0.75, "firn-2": 0.75}
        clean = {k: [r for r in rows if r["cpu_share"] >= floors[k]] for k, rows in
                 (("refmpm", ref), ("firn-1", f1), ("firn-2", f2))}
        if all(clean.values()):
            c_ref, c1, c2 = (med(clean[k], "ps") for k in ("refmpm", "firn-1", "firn-2"))
            log("  without the busy runs: refmpm %.4e, firn-1 %.4e, firn-2 %.4e; firn-1/refmpm %.3f, "
                "firn-2/firn-1 %.3f" % (c_ref, c1, c2, c1 / c_ref, c2 / c1))
    for name, msg in failures.items():
        log("FAILED %s: %s" % (name, msg))

    # The targets of this run: speed and scaling; memory (not measured in the compaction runs)
    # or, for those, the yield share.
    verdicts = [verdict("firn1_over_refmpm", r1), verdict("firn2_over_firn1", r2)]
    if compaction:
        verdicts.append("MET" if share >= YIELD_SHARE_TARGET else "MISSED")
    else:
        verdicts.append(verdict("bytes_per_particle", bpp_particles))
    met = verdicts.count("MET")
    fields = [
        ("model", args.model), ("grid", args.grid), ("steps", args.steps), ("particles", particles),
        ("repeats", args.repeats), ("nproc", mach["nproc"]),
        ("refmpm_ps", "%.4e" % ref_ps), ("firn1_ps", "%.4e" % f1_ps), ("firn2_ps", "%.4e" % f2_ps),
        ("firn1_over_refmpm", "%.3f" % r1), ("firn2_over_firn1", "%.3f" % r2),
        ("bytes_per_particle_total", "%.1f" % bpp_total), ("bytes_per_particle_above_baseline", "%.1f" % bpp_above),
        ("bytes_per_particle_particles_only", "%.1f" % bpp_particles),
        ("targets_met", "%d/3" % met), ("failed", ",".join(failures) or "none"),
    ]
    for t, rows in ftransfer.items():
        fields.insert(-2, ("firn_%s_over_refmpm" % t, "%.3f" % (med(rows, "ps") / ref_ps if rows and ref else nan)))
    if compaction:
        fields.insert(-2, ("yielded_share", "%.3f" % share))
    if fnh:
        fields.insert(-2, ("firn1_nh_ps", "%.4e" % med(fnh, "ps")))
        fields.insert(-2, ("cost_over_neohookean", "%.3f" % nh_cost))
    log("bench: " + " ".join("%s=%s" % kv for kv in fields))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
