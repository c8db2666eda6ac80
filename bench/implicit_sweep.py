#!/usr/bin/env python3
"""Firn implicit bench: what the backward-Euler integrator costs against the explicit one.

1. Stiffness sweep (bench/implicit_jelly.toml: a Neo-Hookean block of 32 768 particles standing
   on a sticky floor, thrown sideways at 0.5 m/s) for E = 1e5 .. 1e9 Pa, explicit and implicit,
   on 1 and 2 ranks: wall seconds per simulated second (stepping_seconds / simulated time), the
   dt used, Newton and Krylov iterations per step, retries (all from diagnostics.csv), and the
   ratio explicit / implicit wall time per simulated second (> 1: implicit is faster).
2. The same for a snow block hitting the floor (bench/implicit_snow.toml, E = 1.4e7 Pa).
3. From -log_view of short 1-rank runs at E = 1e7: one Hessian action (FirnImplicitHessian) per
   particle against one explicit P2G + G2P per particle; and the Krylov iterations with
   implicit.preconditioner = "mass" against the default block_jacobi (full window, E = 1e7).

Every implicit run covers --window simulated seconds with time.dt_max = --dt-max (the implicit
step is CFL-limited on the particle speed only, never on the wave speed). An explicit run covers
the same window, or, when that would take more than --explicit-steps steps (the stiff end), only
that many steps; its figure is then scaled to per simulated second (stepping time / its own
simulated time). All runs are interleaved (the order rotates every repeat) and medians are
printed. It is a measurement: exit 0 whatever the figures, 1 if a run failed (the implicit
solver's exit status 2 included: the table says FAILED and the message is printed), 2 if firn
is missing.

Usage: python3 bench/implicit_sweep.py --build build [--repeats 3] [--quick]
Standard library only (Python >= 3.11 for tomllib). Shares its helpers with run_bench.py.
"""
import argparse
import csv
import datetime
import math
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import run_bench as rb  # noqa: E402  (log, run_firn, run_interleaved, machine_info, ...)

try:
    import tomllib
except ImportError:  # pragma: no cover
    tomllib = None

JELLY = os.path.join(HERE, "implicit_jelly.toml")
SNOW = os.path.join(HERE, "implicit_snow.toml")
YOUNGS = [1e5, 1e6, 1e7, 1e8, 1e9]
QUICK_YOUNGS = [1e5, 1e7]
PROBE_E = 1e7          # E of the -log_view cost runs and of the preconditioner comparison
PROBE_IMPLICIT_STEPS = 3
PROBE_EXPLICIT_STEPS = 30
NAN = float("nan")


# --- scenes -------------------------------------------------------------------------------

def scene_info(path):
    """The figures of a scene the sweep needs: its material, dx, cfl and the body's speed."""
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    name, mat = next(iter(doc["materials"].items()))
    body = doc["bodies"][0]
    return {"path": path, "material": name, "model": mat["model"], "E": float(mat["youngs_modulus"]),
            "nu": float(mat["poisson_ratio"]), "rho": float(mat["density"]),
            "dx": float(doc["domain"]["cell_size"]), "cfl": float(doc["time"].get("cfl", 0.4)),
            "speed": math.sqrt(sum(v * v for v in body.get("velocity", [0.0]))),
            "ppc": int(body.get("particles_per_cell", 0))}


def wave_speed(E, nu, rho):
    """P-wave speed sqrt((lambda + 2 mu) / rho): what the explicit CFL step uses."""
    return math.sqrt(E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / rho)


def explicit_dt(info, E):
    """The explicit step at the start: cfl dx / (|v| + c)."""
    return info["cfl"] * info["dx"] / (info["speed"] + wave_speed(E, info["nu"], info["rho"]))


# --- one run ------------------------------------------------------------------------------

def diagnostics(out_dir):
    """Steps, simulated time, dt (median and smallest, the last step excluded when it was
    shortened to land on time.end) and summed solver counters from diagnostics.csv."""
    with open(os.path.join(out_dir, "diagnostics.csv")) as f:
        rows = list(csv.DictReader(f))[1:]  # row 0 is the initial state
    if not rows:
        raise rb.RunFailed("diagnostics.csv of %s has no step rows" % out_dir)
    dts = [float(r["dt"]) for r in rows]
    body = dts[:-1] if len(dts) > 1 else dts  # the last step may be cut short to land on time.end
    out = {"sim_steps": int(rows[-1]["step"]), "sim_time": float(rows[-1]["time"]),
           "dt": statistics.median(body), "dt_min": min(body)}
    for key in ("newton_iterations", "krylov_iterations", "retries"):
        out[key] = sum(int(float(r[key])) for r in rows) if key in rows[0] else NAN
    return out


def log_events(stdout):
    """{event: (count, max time over ranks in s)} for Firn's events in PETSc's -log_view."""
    events = {}
    for line in stdout.splitlines():
        f = line.split()
        if len(f) > 4 and f[0].startswith("Firn"):
            try:
                events[f[0]] = (int(f[1]), float(f[3]))
            except ValueError:
                pass
    return events


def run_case(args, firn, info, np_, overrides, extra=()):
    def inspect(out_dir, stdout):
        d = diagnostics(out_dir)
        d["events"] = log_events(stdout)
        return d
    r = rb.run_firn(args, firn, info["path"], np_, overrides, args.timeout, extra, inspect)
    r["per_sim"] = r["seconds"] / r["sim_time"]
    steps = max(1, r["sim_steps"])
    r["newton_per_step"] = r["newton_iterations"] / steps
    r["krylov_per_step"] = r["krylov_iterations"] / steps
    return r


def overrides_for(info, E, integrator, dt_max, end, preconditioner=None):
    o = ["materials.%s.youngs_modulus=%r" % (info["material"], E), 'time.integrator="%s"' % integrator,
         "time.dt_max=%r" % dt_max, "time.end=%r" % end]
    if preconditioner:
        o.append('implicit.preconditioner="%s"' % preconditioner)
    return o


def describe(r):
    s = "stepping %7.3f s  sim %.4g s  steps %5d  dt %.3e  wall/sim-s %8.2f s" % (
        r["seconds"], r["sim_time"], r["sim_steps"], r["dt"], r["per_sim"])
    if r["newton_iterations"] == r["newton_iterations"]:
        s += "  newton/step %.2f  krylov/step %.1f  retries %d" % (
            r["newton_per_step"], r["krylov_per_step"], r["retries"])
    return s + "  cpu %.0f%%" % (100 * r["cpu_share"])


# --- report -------------------------------------------------------------------------------

def sci(x):
    """1e5, 1.4e7: a short label for a value."""
    m, e = ("%.3e" % x).split("e")
    return "%se%d" % (m.rstrip("0").rstrip("."), int(e))


def fmt(v, spec):
    return "-" if v != v else spec % v


def spread_pct(rows, key):
    if len(rows) < 2:
        return NAN
    lo, hi = rb.spread(rows, key)
    return 100 * (hi - lo) / rb.med(rows, key)


def sweep_table(title, info, cases, results, failures, args):
    """cases: [(label, E, np, explicit config name, implicit config name)]."""
    rb.log()
    rb.log(title)
    head = ("%-6s %7s %2s | %9s %5s %8s %9s %5s | %9s %5s %6s %7s %6s %3s %9s %5s | %8s %-8s %s" % (
        "E [Pa]", "c [m/s]", "np", "exp dt", "steps", "sim [s]", "wall/sim", "+-%",
        "imp dt", "steps", "newton", "krylov", "kr/exp", "ret", "wall/sim", "+-%", "exp/imp", "faster", "cpu e/i"))
    rb.log(head)
    rb.log("%-6s %7s %2s | %9s %5s %8s %9s %5s | %9s %5s %6s %7s %6s %3s %9s %5s | %8s" % (
        "", "", "", "[s]", "", "", "[s/s]", "", "[s]", "", "/step", "/step", "", "", "[s/s]", "", ""))
    rb.log("-" * len(head))
    lines = []
    for label, E, np_, exp_name, imp_name in cases:
        ex, im = results.get(exp_name, []), results.get(imp_name, [])
        c = wave_speed(E, info["nu"], info["rho"])
        ratio = rb.med(ex, "per_sim") / rb.med(im, "per_sim") if ex and im else NAN
        faster = "-" if ratio != ratio else ("implicit" if ratio > 1 else "explicit")
        exp_part = ("%9s %5s %8s %9s %5s" % (fmt(rb.med(ex, "dt"), "%.3e"), fmt(rb.med(ex, "sim_steps"), "%d"),
                                              fmt(rb.med(ex, "sim_time"), "%.4g"), fmt(rb.med(ex, "per_sim"), "%.2f"),
                                              fmt(spread_pct(ex, "per_sim"), "%.0f"))
                    if ex else "%-41s" % ("FAILED" if exp_name in failures else "-"))
        # Krylov iterations (Hessian actions) per explicit step's worth of simulated time.
        kr_exp = (rb.med(im, "krylov_per_step") * rb.med(ex, "dt") / rb.med(im, "dt")) if ex and im else NAN
        imp_part = ("%9s %5s %6s %7s %6s %3s %9s %5s" % (
            fmt(rb.med(im, "dt"), "%.3e"), fmt(rb.med(im, "sim_steps"), "%d"),
            fmt(rb.med(im, "newton_per_step"), "%.2f"), fmt(rb.med(im, "krylov_per_step"), "%.1f"),
            fmt(kr_exp, "%.2f"), fmt(max(r["retries"] for r in im), "%d"), fmt(rb.med(im, "per_sim"), "%.2f"),
            fmt(spread_pct(im, "per_sim"), "%.0f"))
            if im else "%-60s" % ("FAILED" if imp_name in failures else "-"))
        cpu = "%s/%s" % (fmt(100 * rb.med(ex, "cpu_share"), "%.0f"), fmt(100 * rb.med(im, "cpu_share"), "%.0f"))
        rb.log("%-6s %7.1f %2d | %s | %s | %8s %-8s %s" % (label, c, np_, exp_part, imp_part, fmt(ratio, "%.3f"),
                                                         faster, cpu))
        lines.append((label, np_, ratio))
    rb.log("  wall/sim = stepping_seconds / simulated seconds (median of %d); +-%% = (max - min) / median;"
           % (args.repeats,))
    rb.log("  dt = median step (diagnostics.csv); newton, krylov = iterations per step; ret = step halvings")
    rb.log("  (largest over the repeats); kr/exp = Krylov iterations per explicit dt of simulated time")
    rb.log("  (krylov/step x exp dt / imp dt); exp/imp = explicit wall/sim over implicit wall/sim (> 1:")
    rb.log("  implicit is faster); cpu e/i = median CPU share % of the explicit / implicit runs (CPU s / wall s")
    rb.log("  of each rank's process, start-up included: below about 75 the machine was busy). Explicit runs")
    rb.log("  end after about %d steps where the window would take more." % args.explicit_steps)
    # Scaling 1 -> 2 ranks.
    by = {}
    for label, E, np_, exp_name, imp_name in cases:
        by.setdefault(label, {})[np_] = (exp_name, imp_name)
    scal = [(label, d) for label, d in by.items() if 1 in d and 2 in d]
    if scal:
        rb.log("  speed-up 1 -> 2 ranks (wall/sim of 1 rank / of 2 ranks):")
        for label, d in scal:
            e1, e2 = (results.get(d[n][0], []) for n in (1, 2))
            i1, i2 = (results.get(d[n][1], []) for n in (1, 2))
            se = rb.med(e1, "per_sim") / rb.med(e2, "per_sim") if e1 and e2 else NAN
            si = rb.med(i1, "per_sim") / rb.med(i2, "per_sim") if i1 and i2 else NAN
            rb.log("    E=%-6s explicit %s  implicit %s" % (label, fmt(se, "%.2f"), fmt(si, "%.2f")))
    return lines


def event_cost(rows, events, per):
    """Medians over runs of (calls, ms per call, ns per call and particle) of the summed time of
    `events`; a call is one of the first event's (per="call") or one step (per="step")."""
    vals = []
    for r in rows:
        ev = r["events"]
        if not all(e in ev for e in events):
            continue
        t = sum(ev[e][1] for e in events)
        n = max(1, ev[events[0]][0] if per == "call" else r["steps"])
        vals.append((n, 1e3 * t / n, 1e9 * t / n / r["particles"]))
    if not vals:
        return NAN, NAN, NAN
    return tuple(statistics.median(v[i] for v in vals) for i in range(3))


def parse_floats(text):
    return [float(x) for x in text.split(",") if x.strip()]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default="build", help="build directory holding firn (default build)")
    ap.add_argument("--firn", help="the firn executable (default BUILD/firn)")
    ap.add_argument("--repeats", type=int, help="runs per configuration (default 3; --quick: 1)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: E = %s only, one repeat" % ", ".join("%g" % e for e in QUICK_YOUNGS))
    ap.add_argument("--youngs", type=parse_floats, help="comma-separated E values of the sweep (default %s)"
                    % ",".join("%g" % e for e in YOUNGS))
    ap.add_argument("--ranks", type=lambda s: [int(x) for x in s.split(",")], default=[1, 2],
                    help="comma-separated rank counts (default 1,2)")
    ap.add_argument("--window", type=float, default=0.016, help="simulated seconds per run (default 0.016)")
    ap.add_argument("--dt-max", type=float, default=2e-3,
                    help="time.dt_max of every run [s] (default 2e-3: the implicit step; the explicit one stays "
                         "below it at every E of the sweep)")
    ap.add_argument("--explicit-steps", type=int, default=600,
                    help="explicit runs stop after about this many steps when the window needs more (default 600)")
    ap.add_argument("--no-snow", action="store_true", help="skip the snow scene")
    ap.add_argument("--no-probe", action="store_true", help="skip the -log_view cost runs and the preconditioner runs")
    rb.add_run_options(ap, timeout=900)
    args = ap.parse_args()
    if args.repeats is None:
        args.repeats = 1 if args.quick else 3
    youngs = args.youngs or (QUICK_YOUNGS if args.quick else YOUNGS)
    if args.repeats < 1 or args.window <= 0 or args.dt_max <= 0 or args.explicit_steps < 1 or not youngs:
        ap.error("--repeats >= 1, --window > 0, --dt-max > 0, --explicit-steps >= 1, at least one E")
    if tomllib is None:
        rb.log("implicit_sweep: error: needs Python >= 3.11 (tomllib)")
        return 2
    firn = os.path.abspath(args.firn or os.path.join(args.build, "firn"))
    if not os.access(firn, os.X_OK):
        rb.log("implicit_sweep: error: no firn executable at %s (build it: cmake --build BUILD --target firn)" % firn)
        return 2

    t_start = time.monotonic()
    mach = rb.machine_info()
    rb.log("Firn implicit sweep  %s" % datetime.datetime.now().isoformat(timespec="seconds"))
    rb.log("machine: host=%s nproc=%d cpu=%s load=%s" % (mach["host"], mach["nproc"], mach["cpu"], rb.loadavg()))
    rb.log("firn: %s" % firn)
    jelly, snow = scene_info(JELLY), scene_info(SNOW)
    rb.log("window %g s, time.dt_max %g s for every run (implicit: dt = min(dt_max, cfl dx / max|v|); "
           "explicit: dt = min(dt_max, cfl dx / (max|v| + c))), explicit runs capped at about %d steps, "
           "repeats %d" % (args.window, args.dt_max, args.explicit_steps, args.repeats))

    configs = []

    def end_explicit(info, E):
        return min(args.window, args.explicit_steps * explicit_dt(info, E))

    def add(name, info, E, integrator, np_, end, preconditioner=None, extra=()):
        o = overrides_for(info, E, integrator, args.dt_max, end, preconditioner)
        configs.append((name, lambda: run_case(args, firn, info, np_, o, extra)))

    def add_pair(tag, info, E, np_):
        exp_name, imp_name = "exp %s np%d" % (tag, np_), "imp %s np%d" % (tag, np_)
        add(exp_name, info, E, "explicit", np_, end_explicit(info, E))
        add(imp_name, info, E, "implicit", np_, args.window)
        return exp_name, imp_name

    jelly_cases = []
    for E in youngs:
        for np_ in args.ranks:
            jelly_cases.append((sci(E), E, np_) + add_pair("E=" + sci(E), jelly, E, np_))
    snow_cases = []
    if not args.no_snow:
        for np_ in args.ranks:
            snow_cases.append((sci(snow["E"]), snow["E"], np_) + add_pair("snow", snow, snow["E"], np_))
    names = [n for n, _ in configs]
    mass_name = "imp-mass E=%s np1" % sci(PROBE_E)
    pc_bj = "imp E=%s np1" % sci(PROBE_E)
    if not args.no_probe:
        if pc_bj not in names:
            add(pc_bj, jelly, PROBE_E, "implicit", 1, args.window)
        add(mass_name, jelly, PROBE_E, "implicit", 1, args.window, "mass")
        add("logview imp", jelly, PROBE_E, "implicit", 1, PROBE_IMPLICIT_STEPS * args.dt_max, extra=["-log_view"])
        add("logview exp", jelly, PROBE_E, "explicit", 1, PROBE_EXPLICIT_STEPS * explicit_dt(jelly, PROBE_E),
            extra=["-log_view"])
    for label, info in (("jelly", jelly), ("snow", snow)):
        rb.log("%-5s %s: %s, E %g Pa, nu %g, rho %g kg/m^3, dx %g m, %d particles per cell, body speed %g m/s"
               % (label, os.path.relpath(info["path"]), info["model"], info["E"], info["nu"], info["rho"],
                  info["dx"], info["ppc"], info["speed"]))
    rb.log("%d configurations x %d repeats" % (len(configs), args.repeats))
    rb.log()

    width = max(len(n) for n, _ in configs)
    results, failures = rb.run_interleaved(configs, args.repeats, args.wait_idle, describe, width)
    rb.log()
    rb.log("load after: %s" % rb.loadavg())

    particles = next((rows[0]["particles"] for rows in results.values() if rows), 0)
    summary = []
    summary += [("jelly_E" + label, np_, r) for label, np_, r in sweep_table(
        "1. Stiffness sweep, %s (neo_hookean, %d particles), window %g s, implicit dt_max %g s"
        % (os.path.relpath(JELLY), particles, args.window, args.dt_max), jelly, jelly_cases, results, failures, args)]
    if snow_cases:
        summary += [("snow", np_, r) for _, np_, r in sweep_table(
            "2. Snow, %s (snow, E = %s Pa), window %g s, implicit dt_max %g s"
            % (os.path.relpath(SNOW), sci(snow["E"]), args.window, args.dt_max),
            snow, snow_cases, results, failures, args)]

    fields = [("repeats", args.repeats), ("window", "%g" % args.window), ("dt_max", "%g" % args.dt_max)]
    if not args.no_probe:
        lv_i, lv_e = results.get("logview imp", []), results.get("logview exp", [])
        rb.log()
        rb.log("3. Cost per particle, -log_view, 1 rank, E = %s Pa (implicit %d steps, explicit %d steps; median of %d)"
               % (sci(PROBE_E), PROBE_IMPLICIT_STEPS, PROBE_EXPLICIT_STEPS, args.repeats))
        rb.log("  %-46s %6s %9s %12s %9s" % ("what (events)", "calls", "ms/call", "ns/particle", "/ Hessian"))
        hess = event_cost(lv_i, ["FirnImplicitHessian"], "call")[2]
        for label, rows, ev, per in (
                ("Hessian action (FirnImplicitHessian)", lv_i, ["FirnImplicitHessian"], "call"),
                ("residual (FirnImplicitResidual)", lv_i, ["FirnImplicitResidual"], "call"),
                ("preconditioner set-up (FirnImplicitPCSetUp)", lv_i, ["FirnImplicitPCSetUp"], "call"),
                ("energy, line search (FirnImplicitEnergy)", lv_i, ["FirnImplicitEnergy"], "call"),
                ("implicit step: solve (FirnImplicitSolve)", lv_i, ["FirnImplicitSolve"], "call"),
                ("implicit step: P2G inertia + G2P", lv_i, ["FirnP2G", "FirnG2P"], "step"),
                ("explicit step: P2G + G2P (FirnP2G + FirnG2P)", lv_e, ["FirnP2G", "FirnG2P"], "step")):
            n, ms, ns = event_cost(rows, ev, per)
            rb.log("  %-46s %6s %9s %12s %9s" % (label, fmt(n, "%d"), fmt(ms, "%.3f"), fmt(ns, "%.1f"),
                                               fmt(ns / hess, "%.2f")))
        p2g_g2p = event_cost(lv_e, ["FirnP2G", "FirnG2P"], "step")[2]
        rb.log("  %-46s %6s %9s %12s" % ("ratio Hessian action / explicit P2G + G2P", "", "",
                                         fmt(hess / p2g_g2p, "%.3f")))
        bj, mass = results.get(pc_bj, []), results.get(mass_name, [])
        k_bj, k_mass = rb.med(bj, "krylov_per_step"), rb.med(mass, "krylov_per_step")
        w_bj, w_mass = rb.med(bj, "per_sim"), rb.med(mass, "per_sim")
        rb.log()
        rb.log("   Preconditioner, E = %s Pa, 1 rank, window %g s   krylov/step  newton/step  wall/sim [s/s]"
               % (sci(PROBE_E), args.window))
        for label, rows in (("implicit.preconditioner = block_jacobi (default)", bj),
                            ("implicit.preconditioner = mass", mass)):
            rb.log("  %-50s %11s %12s %14s" % (label, fmt(rb.med(rows, "krylov_per_step"), "%.1f"),
                                               fmt(rb.med(rows, "newton_per_step"), "%.2f"),
                                               fmt(rb.med(rows, "per_sim"), "%.2f")))
        rb.log("  %-50s %11s %12s %14s" % ("ratio mass / block_jacobi", fmt(k_mass / k_bj, "%.3f"), "",
                                           fmt(w_mass / w_bj, "%.3f")))
        fields += [("hessian_ns_per_particle", fmt(hess, "%.1f")), ("p2g_g2p_ns_per_particle", fmt(p2g_g2p, "%.1f")),
                   ("hessian_over_p2g_g2p", fmt(hess / p2g_g2p, "%.3f")),
                   ("krylov_mass_over_block_jacobi", fmt(k_mass / k_bj, "%.3f"))]

    for name, msg in failures.items():
        rb.log("FAILED %s: %s" % (name, msg))
    wins = sum(1 for _, _, r in summary if r == r and r > 1)
    fields += [("implicit_faster", "%d/%d" % (wins, sum(1 for _, _, r in summary if r == r)))]
    fields += [("exp_over_imp_%s_np%d" % (label, np_), fmt(r, "%.3f")) for label, np_, r in summary]
    fields += [("failed", ",".join(n.replace(" ", "_") for n in failures) or "none"),
               ("seconds", "%.0f" % (time.monotonic() - t_start))]
    rb.log("implicit_sweep: " + " ".join("%s=%s" % kv for kv in fields))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
