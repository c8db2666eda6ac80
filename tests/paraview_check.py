#!/usr/bin/env python3
"""Open Firn output in ParaView's XDMF (v2) reader, headless, and compare with the HDF5.

    paraview_check.py DIR [DIR ...] [--expect-particles N] [--expect-frames K]

For each DIR: XDMFReader on DIR/particles.xmf (absolute path) must list the XDMF's time
steps; at each time step the output must have N points and N vertex cells (the Polyvertex
connectivity), one point array per field, and every value equal to the HDF5 data (2-D
positions and vectors padded with z = 0, tensors flattened). Exit 77 (CTest "skipped") when
paraview is not importable: `apt-get install paraview`.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), "..", "postprocess"))
import firn_frames  # noqa: E402

try:
    from paraview import servermanager
    from paraview.simple import Delete, XDMFReader
    from vtk.util.numpy_support import vtk_to_numpy
except ImportError as e:
    print(f"SKIP: paraview is not importable in {sys.executable} ({e})")
    sys.exit(77)


def first_leaf(data):
    """The reader yields an unstructured grid; unwrap a multiblock if a version nests it."""
    while data is not None and data.IsA("vtkMultiBlockDataSet"):
        data = data.GetBlock(0)
    return data


def expected_array(values, dim):
    """How VTK shows a field: vectors of dim components padded to 3, tensors flattened."""
    n = values.shape[0]
    flat = values.reshape(n, -1) if values.ndim > 1 else values
    if values.ndim == 2 and values.shape[1] == dim == 2:
        flat = np.hstack([flat, np.zeros((n, 1), flat.dtype)])
    return flat


def check_time_step(reader, ref, problems):
    reader.UpdatePipeline(ref.time)
    data = first_leaf(servermanager.Fetch(reader))
    where = f"t={ref.time!r} ({os.path.basename(ref.path)})"
    if data is None:
        problems.append(f"{where}: reader produced no dataset")
        return
    if data.GetNumberOfPoints() != ref.particles or data.GetNumberOfCells() != ref.particles:
        problems.append(f"{where}: {data.GetNumberOfPoints()} points, {data.GetNumberOfCells()} "
                        f"cells, expected {ref.particles} of each")
        return
    frame = firn_frames.load_frame(ref.path)
    dim = frame.get("dim", frame["position"].shape[1])
    # Raw component order (vtk_to_numpy), not dataset_adapter, whose (3, 3) view of a
    # 9-component array is the transpose of VTK's (and the file's) row-major order.
    point_data = data.GetPointData()
    fields = {i.role for i in ref.items if i.role not in ("Topology", "Geometry")}
    got_names = {point_data.GetArrayName(i) for i in range(point_data.GetNumberOfArrays())}
    if got_names != fields:
        problems.append(f"{where}: point arrays {sorted(got_names)}, expected {sorted(fields)}")
    checks = [("points", vtk_to_numpy(data.GetPoints().GetData()), expected_array(frame["position"], dim))]
    checks += [(name, vtk_to_numpy(point_data.GetArray(name)), expected_array(frame[name], dim))
               for name in sorted(fields & got_names)]
    for name, got, want in checks:
        # vtk_to_numpy gives (tuples, components): the shape checks VTK's own split.
        if got.shape != want.shape or not np.array_equal(got.astype(want.dtype), want):
            problems.append(f"{where}: {name} differs from the HDF5 data "
                            f"(ParaView {got.dtype}{got.shape}, file {want.dtype}{want.shape})")


def check_directory(directory, expect_particles, expect_frames):
    problems = []
    refs = firn_frames.list_frames(directory)
    # An absolute path: some ParaView XDMF readers abort on a bare file name.
    reader = XDMFReader(FileNames=[os.path.abspath(os.path.join(directory, firn_frames.INDEX_NAME))])
    reader.UpdatePipelineInformation()
    steps = reader.TimestepValues  # a list, or a bare number when there is one time step
    times = [float(t) for t in steps] if hasattr(steps, "__len__") else [float(steps)]
    if times != [r.time for r in refs]:
        problems.append(f"time steps {times}, XDMF lists {[r.time for r in refs]}")
    if expect_frames is not None and len(times) != expect_frames:
        problems.append(f"{len(times)} time steps, expected {expect_frames}")
    for ref in refs:
        if expect_particles is not None and ref.particles != expect_particles:
            problems.append(f"t={ref.time!r}: N={ref.particles}, expected {expect_particles}")
        check_time_step(reader, ref, problems)
    arrays = sorted(reader.PointData.keys())
    Delete(reader)
    return problems, times, arrays


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("directories", nargs="+", metavar="DIR")
    parser.add_argument("--expect-particles", type=int)
    parser.add_argument("--expect-frames", type=int)
    args = parser.parse_args(argv)
    failed = False
    for directory in args.directories:
        problems, times, arrays = check_directory(directory, args.expect_particles, args.expect_frames)
        if problems:
            failed = True
            print(f"FAIL {directory}:")
            for p in problems:
                print(f"  - {p}")
        else:
            print(f"OK   {directory}: time steps {times}, point arrays {arrays}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
