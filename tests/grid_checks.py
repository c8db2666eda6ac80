#!/usr/bin/env python3
"""End-to-end checks of grid output (`output.grid = true`): run `firn`, read what it wrote.

    grid_checks.py run FIRN SCENE WORKDIR [--ranks N] [--set KEY=VALUE ...]
                   [--free-fall] [--extra]
    grid_checks.py compare DIR_A DIR_B [--rtol 1e-12]
    grid_checks.py tamper DIR WORKDIR

run      runs the scene with output.grid = true (and -log_view) into WORKDIR/out, over stale
         grid files of an "earlier run", and checks (validate()):
         - the stale grid_000999.h5 is gone, grid.xmf was rewritten, a user's file stays, no *.tmp;
         - every particles_NNNNNN.h5 has a grid_NNNNNN.h5 and no other grid file exists;
         - root attributes: time and step equal the particle frame's, dim, origin =
           domain.lower - pad dx, spacing = dx (pad and the node counts from `firn --check`);
         - /grid/mass has shape (nz,) ny, nx = the node counts, /grid/velocity (..., dim);
         - mass >= 0, velocity 0 where mass is 0;
         - total grid mass = total particle mass of the frame (1e-12 relative);
         - grid momentum sum(m v) = particle momentum sum(m v) of the frame, per axis, to 1e-12
           relative to sum(m |v|): G2P gives the particles exactly the grid's momentum
           (v_p = sum_i w_ip v_i; FLIP's history term carries the P2G momentum), walls
           included; frame 0 is P2G of the initial state, whose affine terms add no momentum;
         - with --free-fall (a body in free fall, touching nothing): the velocity of every node
           with mass is v0 + g t (v0 = the first body's velocity, g = physics.gravity);
         - grid.xmf parses (xml.etree) as an XDMF temporal collection, one 3DCoRectMesh per
           frame with the frame's time, Dimensions = the dataset's shape ((1, ny, nx) for a 2-D
           (ny, nx)), origin and spacing in z, y, x order, attributes mass (Scalar) and velocity
           (Vector) pointing at existing datasets of the stated Dimensions;
         - -log_view lists the FirnGridOutput event.
         --extra also checks that grid output does not change the particle frames (a run with
         output.grid = false gives identical files) and removes this run's grid files, and that
         output.enabled = false writes nothing.
compare  the grid files of two runs (e.g. 1 and 2 ranks) hold the same frames with the same
         attributes and values equal to rtol times each dataset's largest magnitude.
tamper   copies DIR (a run's output) and checks that validate() rejects a perturbed mass, a
         perturbed velocity, a wrong XDMF Dimensions and a missing grid frame: the checks can
         fail.
"""
import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET

import h5py
import numpy as np

import firn_run

CHECK_GRID = re.compile(r"^grid (\d+(?: x \d+)*) nodes \(\d+, including (\d+) padding node\(s\) per side\), "
                        r"cell size ([0-9.eE+-]+) m$", re.M)


def mpirun(firn, scene, ranks, extra, cwd):
    cmd = firn_run.firn_command(firn, ranks, [scene] + extra)
    p = subprocess.run(cmd, cwd=cwd, env=firn_run.mpi_env(), capture_output=True, text=True, timeout=600)
    print("$", " ".join(cmd), "->", p.returncode)
    if p.returncode != 0:
        print("--- stdout\n" + p.stdout[-3000:] + "\n--- stderr\n" + p.stderr[-3000:])
    return p


def fail(problems):
    for msg in problems:
        print("FAIL:", msg)
    sys.exit(1)


def grid_info(firn, scene, sets, cwd):
    """Node counts (x, y, z), pad and dx as `firn --check` reports them."""
    p = mpirun(firn, scene, 1, ["--check"] + sets, cwd)
    m = CHECK_GRID.search(p.stdout)
    if p.returncode != 0 or not m:
        fail(["firn --check did not describe the grid:\n" + p.stdout + p.stderr])
    nodes = [int(n) for n in m.group(1).split(" x ")]
    return {"nodes": nodes, "pad": int(m.group(2)), "dx": float(m.group(3))}


def frame_numbers(out, prefix):
    names = glob.glob(os.path.join(out, prefix + "_*.h5"))
    return sorted(int(re.fullmatch(prefix + r"_(\d{6})\.h5", os.path.basename(n)).group(1)) for n in names)


def close(a, b, scale, rtol=1e-12):
    return abs(a - b) <= rtol * max(scale, 1e-300)


def check_xdmf(out, frames, dim, problems):
    path = os.path.join(out, "grid.xmf")
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        problems.append(f"grid.xmf does not parse: {e}")
        return
    collection = root.find("Domain/Grid")
    if collection is None or collection.get("GridType") != "Collection" or \
            collection.get("CollectionType") != "Temporal":
        problems.append("grid.xmf: no temporal collection")
        return
    grids = collection.findall("Grid")
    if len(grids) != len(frames):
        problems.append(f"grid.xmf lists {len(grids)} frames, {len(frames)} grid files exist")
    for g in grids:
        name = g.get("Name", "?")
        items = g.findall("Attribute")
        files = {os.path.basename(a.find("DataItem").text.strip().split(":")[0]) for a in items}
        if len(files) != 1:
            problems.append(f"grid.xmf {name}: attributes point into {sorted(files)}, expected one file")
            continue
        h5name = files.pop()
        h5path = os.path.join(out, h5name)
        if not os.path.exists(h5path):
            problems.append(f"grid.xmf {name}: {h5name} does not exist")
            continue
        with h5py.File(h5path, "r") as f:
            shape = f["grid/mass"].shape
            expect = tuple(shape) if dim == 3 else (1,) + tuple(shape)
            t = g.find("Time")
            if t is None or float(t.get("Value")) != f.attrs["time"]:
                problems.append(f"grid.xmf {name}: Time differs from {h5name}'s time attribute")
            topo = g.find("Topology")
            if topo is None or topo.get("TopologyType") != "3DCoRectMesh" or \
                    tuple(int(d) for d in topo.get("Dimensions").split()) != expect:
                problems.append(f"grid.xmf {name}: topology is not a 3DCoRectMesh of Dimensions {expect}")
            geo = g.find("Geometry")
            if geo is None or geo.get("GeometryType") != "ORIGIN_DXDYDZ":
                problems.append(f"grid.xmf {name}: geometry is not ORIGIN_DXDYDZ")
            else:
                origin, spacing = ([float(v) for v in d.text.split()] for d in geo.findall("DataItem"))
                want_origin = list(f.attrs["origin"][::-1]) + ([] if dim == 3 else [])
                if dim == 2:
                    want_origin = [0.0] + want_origin
                if origin != want_origin or spacing != [float(f.attrs["spacing"])] * 3:
                    problems.append(f"grid.xmf {name}: origin {origin} / spacing {spacing} differ from the "
                                    f"file's attributes (z, y, x order)")
            kinds = {}
            for a in items:
                item = a.find("DataItem")
                dataset = item.text.strip().split(":", 1)[1]
                dims = tuple(int(d) for d in item.get("Dimensions").split())
                kinds[a.get("Name")] = a.get("AttributeType")
                if dataset not in f:
                    problems.append(f"grid.xmf {name}: {h5name}:{dataset} does not exist")
                    continue
                stored = f[dataset].shape
                want = tuple(stored) if dim == 3 else (1,) + tuple(stored)
                if dims != want or (a.get("AttributeType") == "Vector" and dims[:3] != expect) or \
                        (a.get("AttributeType") == "Scalar" and dims != expect):
                    problems.append(f"grid.xmf {name}: {dataset} declared {dims}, stored {stored}")
                if item.get("NumberType") != "Float" or item.get("Precision") != "8" or f[dataset].dtype != "<f8":
                    problems.append(f"grid.xmf {name}: {dataset} is not declared/stored as float64")
            if kinds != {"mass": "Scalar", "velocity": "Vector"}:
                problems.append(f"grid.xmf {name}: attributes {kinds}, expected mass Scalar, velocity Vector")


def validate(out, info, free_fall=None):
    """Problems found in the grid output in `out` (an empty list: all good)."""
    problems = []
    scene = tomllib.load(open(os.path.join(out, "scene.toml"), "rb"))
    dim = scene["domain"]["dim"]
    lower = np.array(scene["domain"]["lower"], float)
    gravity = np.array(scene.get("physics", {}).get("gravity", [0.0] * dim), float)
    particle_frames, grid_frames = frame_numbers(out, "particles"), frame_numbers(out, "grid")
    if not particle_frames or particle_frames != grid_frames:
        problems.append(f"particle frames {particle_frames} but grid frames {grid_frames}")
    leftovers = [f for f in os.listdir(out) if f.endswith(".tmp")]
    if leftovers:
        problems.append(f"temporary files left: {leftovers}")
    nodes = info["nodes"]
    want_shape = tuple(reversed(nodes))
    for n in grid_frames:
        name = f"grid_{n:06d}.h5"
        with h5py.File(os.path.join(out, name), "r") as g, \
                h5py.File(os.path.join(out, f"particles_{n:06d}.h5"), "r") as p:
            for key in ("time", "step", "dim"):
                if key not in g.attrs or (key in p.attrs and g.attrs[key] != p.attrs[key]):
                    problems.append(f"{name}: attribute {key} missing or differs from the particle frame")
            if g.attrs.get("dim") != dim:
                problems.append(f"{name}: dim attribute {g.attrs.get('dim')}, scene has {dim}")
            origin = np.asarray(g.attrs.get("origin", []))
            if origin.shape != (dim,) or not np.allclose(origin, lower - info["pad"] * info["dx"], rtol=0, atol=1e-12):
                problems.append(f"{name}: origin {origin}, expected lower - pad dx = {lower - info['pad'] * info['dx']}")
            if not close(float(g.attrs.get("spacing", np.nan)), info["dx"], info["dx"]):
                problems.append(f"{name}: spacing {g.attrs.get('spacing')}, expected {info['dx']}")
            if "grid/mass" not in g or "grid/velocity" not in g:
                problems.append(f"{name}: no /grid/mass or /grid/velocity")
                continue
            m, v = g["grid/mass"][()], g["grid/velocity"][()]
            if m.shape != want_shape or v.shape != want_shape + (dim,):
                problems.append(f"{name}: shapes {m.shape}, {v.shape}; node counts (z, y, x) {want_shape}")
                continue
            if (m < 0).any() or (v[m == 0] != 0).any():
                problems.append(f"{name}: negative mass, or velocity on a node without mass")
            pm, pv = p["particles/mass"][()], p["particles/velocity"][()]
            if not close(m.sum(), pm.sum(), pm.sum()):
                problems.append(f"{name}: grid mass {m.sum()!r} != particle mass {pm.sum()!r}")
            gmom = (m[..., None] * v).reshape(-1, dim).sum(axis=0)
            pmom = (pm[:, None] * pv).sum(axis=0)
            scale = (pm[:, None] * np.abs(pv)).sum(axis=0)
            for d in range(dim):
                if not close(gmom[d], pmom[d], scale[d]):
                    problems.append(f"{name}: grid momentum[{d}] {gmom[d]!r} != particle momentum {pmom[d]!r}")
            if free_fall is not None:
                want = free_fall + gravity * g.attrs["time"]
                err = np.abs(v[m > 0] - want).max()
                if err > 1e-9 * (np.abs(want).max() + 1):
                    problems.append(f"{name}: free fall: node velocity off v0 + g t = {want} by {err:.3g}")
    check_xdmf(out, grid_frames, dim, problems)
    return problems


def cmd_run(args):
    work = os.path.abspath(args.workdir)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    sets = []
    for s in args.set:
        sets += ["--set", s]
    info = grid_info(args.firn, args.scene, sets, work)
    out = os.path.join(work, "out")
    os.makedirs(out)
    for name, text in (("grid_000999.h5", ""), ("grid.xmf", "stale"), ("notes.txt", "mine")):
        with open(os.path.join(out, name), "w") as f:
            f.write(text)
    p = mpirun(args.firn, args.scene, args.ranks, ["--output", out, "--set", "output.grid=true", "-log_view"] + sets,
               work)
    problems = [] if p.returncode == 0 else ["the run failed"]
    if "FirnGridOutput" not in p.stdout:
        problems.append("-log_view does not list FirnGridOutput")
    if os.path.exists(os.path.join(out, "grid_000999.h5")) or not os.path.exists(os.path.join(out, "notes.txt")):
        problems.append("the stale grid_000999.h5 was kept, or a user's file removed")
    scene = tomllib.load(open(os.path.join(out, "scene.toml"), "rb")) if p.returncode == 0 else {}
    free_fall = np.array(scene["bodies"][0].get("velocity", [0.0] * scene["domain"]["dim"]), float) \
        if args.free_fall and scene else None
    if p.returncode == 0:
        problems += validate(out, info, free_fall)
    if problems:
        fail(problems)
    frames = frame_numbers(out, "grid")
    print(f"PASS run: {len(frames)} grid frames of {' x '.join(map(str, info['nodes']))} nodes on {args.ranks} rank(s)")

    if args.extra:
        # Grid output leaves the particle frames alone, and a run without it removes the grid files.
        # (Into a copy of this run's output, so that `out` stays for the compare tests.)
        nogrid = os.path.join(work, "nogrid")
        shutil.copytree(out, nogrid)
        p = mpirun(args.firn, args.scene, args.ranks, ["--output", nogrid, "--set", "output.grid=false"] + sets, work)
        if p.returncode != 0:
            fail(["the run without grid output failed"])
        if frame_numbers(nogrid, "grid") or os.path.exists(os.path.join(nogrid, "grid.xmf")):
            fail(["a run without grid output left the earlier run's grid files"])
        if frame_numbers(nogrid, "particles") != frames:
            fail(["a run without grid output wrote other particle frames"])
        for n in frames:
            with h5py.File(os.path.join(out, f"particles_{n:06d}.h5"), "r") as a, \
                    h5py.File(os.path.join(nogrid, f"particles_{n:06d}.h5"), "r") as b:
                for key in a["particles"]:
                    if not np.array_equal(a["particles"][key][()], b["particles"][key][()]):
                        fail([f"frame {n}: particles/{key} differs with and without grid output"])
        off = os.path.join(work, "disabled")
        p = mpirun(args.firn, args.scene, args.ranks,
                   ["--output", off, "--set", "output.grid=true", "--set", "output.enabled=false"] + sets, work)
        if p.returncode != 0 or os.path.exists(off):
            fail(["output.enabled = false with output.grid = true wrote something (or failed)"])
        print("PASS extra: particle frames identical without grid output, grid files removed, "
              "output.enabled = false writes nothing")


def cmd_compare(args):
    a_frames, b_frames = frame_numbers(args.a, "grid"), frame_numbers(args.b, "grid")
    problems = []
    if not a_frames or a_frames != b_frames:
        fail([f"grid frames differ: {a_frames} vs {b_frames}"])
    worst = 0.0
    for n in a_frames:
        name = f"grid_{n:06d}.h5"
        with h5py.File(os.path.join(args.a, name), "r") as fa, h5py.File(os.path.join(args.b, name), "r") as fb:
            for key in ("time", "step", "dim", "origin", "spacing"):
                if not np.array_equal(fa.attrs[key], fb.attrs[key]):
                    problems.append(f"{name}: attribute {key}: {fa.attrs[key]} vs {fb.attrs[key]}")
            for key in ("mass", "velocity"):
                x, y = fa["grid"][key][()], fb["grid"][key][()]
                if x.shape != y.shape:
                    problems.append(f"{name}: {key} shapes {x.shape} vs {y.shape}")
                    continue
                scale = max(np.abs(x).max(), 1e-300)
                diff = np.abs(x - y).max() / scale
                worst = max(worst, diff)
                if diff > args.rtol:
                    problems.append(f"{name}: {key} differs by {diff:.3g} of its largest value (> {args.rtol})")
    if problems:
        fail(problems)
    print(f"PASS compare: {len(a_frames)} frames, largest difference {worst:.3g} of a dataset's largest value")


def cmd_tamper(args):
    work = os.path.abspath(args.workdir)
    shutil.rmtree(work, ignore_errors=True)
    scene = tomllib.load(open(os.path.join(args.dir, "scene.toml"), "rb"))
    with h5py.File(os.path.join(args.dir, "grid_000000.h5"), "r") as g:
        nodes = list(reversed(g["grid/mass"].shape))
        dx = float(g.attrs["spacing"])
        pad = int(round((scene["domain"]["lower"][0] - g.attrs["origin"][0]) / dx))
    info = {"nodes": nodes, "pad": pad, "dx": dx}
    if validate(args.dir, info):
        fail(["the untouched output does not validate"])

    def perturb_mass(out):
        with h5py.File(os.path.join(out, "grid_000001.h5"), "r+") as g:
            m = g["grid/mass"]
            a = m[()]
            a[a > 0] *= 1 + 1e-9
            m[...] = a

    def perturb_velocity(out):
        with h5py.File(os.path.join(out, "grid_000001.h5"), "r+") as g:
            v = g["grid/velocity"]
            a = v[()]
            a[g["grid/mass"][()] > 0, 0] += 1e-6  # only where there is mass: the momentum check
            v[...] = a

    def wrong_xdmf(out):
        path = os.path.join(out, "grid.xmf")
        text = open(path).read()
        first = re.search(r'TopologyType="3DCoRectMesh" Dimensions="(\d+) ', text)
        text = text.replace(first.group(0), first.group(0).replace(first.group(1), str(int(first.group(1)) + 1)), 1)
        open(path, "w").write(text)

    def missing_frame(out):
        os.remove(os.path.join(out, "grid_000001.h5"))

    for name, damage in (("mass", perturb_mass), ("velocity", perturb_velocity), ("xdmf", wrong_xdmf),
                         ("missing", missing_frame)):
        copy = os.path.join(work, name)
        shutil.copytree(args.dir, copy)
        damage(copy)
        found = validate(copy, info)
        if not found:
            fail([f"validate() accepted output with a damaged {name}"])
        print(f"damaged {name}: rejected ({found[0]})")
    print("PASS tamper")


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("firn")
    r.add_argument("scene")
    r.add_argument("workdir")
    r.add_argument("--ranks", type=int, default=1)
    r.add_argument("--set", action="append", default=[])
    r.add_argument("--free-fall", action="store_true")
    r.add_argument("--extra", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--rtol", type=float, default=1e-12)
    t = sub.add_parser("tamper")
    t.add_argument("dir")
    t.add_argument("workdir")
    args = ap.parse_args()
    if args.command == "run":
        args.scene = os.path.abspath(args.scene)
        cmd_run(args)
    elif args.command == "compare":
        cmd_compare(args)
    else:
        cmd_tamper(args)


if __name__ == "__main__":
    main()
