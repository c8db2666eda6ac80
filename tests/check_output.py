#!/usr/bin/env python3
"""Validate Firn output directories independently of the C++ writer.

    check_output.py DIR [DIR ...] [--expect-particles N] [--expect-frames K]

For each DIR: particles.xmf parses as an XDMF 2 temporal collection; every DataItem
`file.h5:/dataset` exists with the Dimensions the XDMF states (a Matrix attribute may
declare the per-particle extents flattened: see xdmf_attribute in src/io.cpp); every dataset
under /particles has the same first dimension N, matching the XDMF and the file's
`particles` attribute; the `time` attribute matches the XDMF Time; ids are unique;
connectivity is 0..N-1; every field is listed in the XDMF; no *.tmp file is left.
Prints every problem found and exits 1 if there is any.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), "..", "postprocess"))
import firn_frames  # noqa: E402

# XDMF (NumberType, Precision) -> acceptable numpy dtypes of the stored dataset. 64-bit
# unsigned data is declared as Int 8 (XDMF 2 readers lack UInt 8).
NUMBER_TYPES = {
    ("Float", 8): {np.dtype("<f8")},
    ("Float", 4): {np.dtype("<f4")},
    ("Int", 4): {np.dtype("<i4")},
    ("Int", 8): {np.dtype("<i8"), np.dtype("<u8")},
    ("UInt", 4): {np.dtype("<u4")},
}


def check_item(item, files, problems):
    """DataItem `item` refers to an existing dataset of the stated shape and type."""
    import h5py

    where = f"{os.path.basename(item.file)}:{item.dataset} ({item.role})"
    if not os.path.exists(item.file):
        problems.append(f"{where}: file does not exist")
        return
    f = files.setdefault(item.file, h5py.File(item.file, "r"))
    if item.dataset not in f:
        problems.append(f"{where}: dataset does not exist")
        return
    shape = f[item.dataset].shape
    flattened = (shape[0], int(np.prod(shape[1:], dtype=np.int64))) if len(shape) > 1 else shape
    allowed = [shape] + ([flattened] if item.attribute_type == "Matrix" else [])
    if item.dimensions not in allowed:
        problems.append(f"{where}: XDMF Dimensions {item.dimensions} but dataset shape {shape}")
    dtype = f[item.dataset].dtype
    if dtype not in NUMBER_TYPES.get((item.number_type, item.precision), set()):
        problems.append(f"{where}: XDMF {item.number_type} {item.precision} but dataset is {dtype}")


def check_frame_file(ref, index_fields, problems):
    """The frame's own contents: one N for every dataset, attributes, ids, connectivity."""
    name = os.path.basename(ref.path)
    try:
        frame = firn_frames.load_frame(ref.path)
    except (OSError, KeyError) as e:
        problems.append(f"{name}: cannot load: {e}")
        return None
    arrays = {k: v for k, v in frame.items() if isinstance(v, np.ndarray)}
    for field, a in arrays.items():
        if a.ndim == 0 or a.shape[0] != ref.particles:
            problems.append(f"{name}: /particles/{field} has shape {a.shape}, "
                            f"expected first dimension N={ref.particles} (from the XDMF)")
    if frame["time"] != ref.time:
        problems.append(f"{name}: time attribute {frame['time']!r} != XDMF Time {ref.time!r}")
    for field in ("position", "id", "connectivity"):
        if field not in arrays:
            problems.append(f"{name}: no /particles/{field}")
    if "id" in arrays:
        ids, counts = np.unique(arrays["id"], return_counts=True)
        if np.any(counts != 1):
            problems.append(f"{name}: {int(np.sum(counts > 1))} ids occur more than once, "
                            f"e.g. {ids[counts > 1][:5].tolist()}")
    if "connectivity" in arrays and not np.array_equal(arrays["connectivity"], np.arange(ref.particles)):
        problems.append(f"{name}: connectivity is not 0..N-1")
    missing = set(arrays) - index_fields - {"position", "connectivity"}
    if missing:
        problems.append(f"{name}: datasets not listed in the XDMF: {sorted(missing)}")
    return frame


def check_directory(directory, expect_particles, expect_frames):
    problems = []
    leftovers = [f for f in os.listdir(directory) if f.endswith(".tmp")]
    if leftovers:
        problems.append(f"temporary files left: {leftovers}")
    try:
        frames = firn_frames.list_frames(directory)
    except (OSError, ValueError, SyntaxError) as e:  # ET.ParseError is a SyntaxError
        return [f"{firn_frames.INDEX_NAME}: {e}"], []
    if expect_frames is not None and len(frames) != expect_frames:
        problems.append(f"{len(frames)} frames in the XDMF, expected {expect_frames}")
    times = [f.time for f in frames]
    if times != sorted(times):
        problems.append(f"frames are not in time order: {times}")

    files = {}
    try:
        for ref in frames:
            if ref.topology_type != "Polyvertex":
                problems.append(f"{ref.name}: TopologyType {ref.topology_type!r}, expected Polyvertex")
            if not any(i.role == "Topology" for i in ref.items):
                problems.append(f"{ref.name}: Topology has no connectivity DataItem (ParaView draws nothing)")
            if expect_particles is not None and ref.particles != expect_particles:
                problems.append(f"{ref.name}: N={ref.particles}, expected {expect_particles}")
            for item in ref.items:
                check_item(item, files, problems)
            index_fields = {i.role for i in ref.items if i.role not in ("Topology", "Geometry")}
            frame = check_frame_file(ref, index_fields, problems)
            if frame is not None and "dim" in frame:
                expected = {2: "XY", 3: "XYZ"}.get(frame["dim"])
                if ref.geometry_type != expected:
                    problems.append(f"{ref.name}: GeometryType {ref.geometry_type!r} for dim {frame['dim']}")
    finally:
        for f in files.values():
            f.close()
    return problems, frames


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("directories", nargs="+", metavar="DIR")
    parser.add_argument("--expect-particles", type=int, help="N in every frame")
    parser.add_argument("--expect-frames", type=int, help="number of frames in the XDMF")
    args = parser.parse_args(argv)

    failed = False
    for directory in args.directories:
        if not os.path.isdir(directory):
            print(f"FAIL {directory}: not a directory")
            failed = True
            continue
        problems, frames = check_directory(directory, args.expect_particles, args.expect_frames)
        if problems:
            failed = True
            print(f"FAIL {directory}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  - {p}")
        else:
            counts = sorted({f.particles for f in frames})
            print(f"OK   {directory}: {len(frames)} frames, N = {counts}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
