#!/usr/bin/env pvbatch
"""Render the last frame of a Firn run with ParaView, coloured by pressure, to a PNG.

    xvfb-run -a -s "-screen 0 1280x1024x24 -noreset" pvbatch --force-offscreen-rendering \\
        postprocess/render_paraview.py OUTPUT_DIR [-o FILE.png] [--field NAME] [--time T]
        [--range MIN MAX] [--size W H] [--point-size PX] [--opacity A]

OUTPUT_DIR holds particles.xmf; the PNG goes to OUTPUT_DIR/NAME.png (pressure.png) unless -o
says otherwise. --field colours by another point array (J, mass, material, id, or a vector or
tensor such as velocity, shown by magnitude); --time renders the frame nearest T instead of the
last. The colour range is the field's 1st to 99th percentile at that frame (so a few
particles next to a wall do not wash out the picture) unless --range gives it. --opacity below
1 shows the particles behind others in 3-D. Run it serially (pvbatch under mpirun hung here)
and with xvfb-run on a machine without a display (pvbatch aborts without X), keeping Xvfb's
-noreset: pvbatch connects three times in a row, and a connection made while Xvfb resets after
the last client left fails ("bad X server connection"). Debian: apt-get install paraview
python3-paraview xvfb xauth.

The view looks along -z with parallel projection, x to the right and y up; the last line
printed gives the camera (focal point and parallel scale: the image's centre and half its
height in metres), from which a pixel's position follows (tests/paraview_render.py uses it).

The same steps by hand in the ParaView GUI: File > Open > particles.xmf (choose the "XDMF
Reader"), Apply, then the last-time-step button, and colour by "pressure".
"""

import argparse
import os
import sys

import numpy as np
from paraview import servermanager
from paraview.simple import (ColorBy, GetActiveViewOrCreate, GetAnimationScene, GetColorTransferFunction,
                             GetScalarBar, Render, ResetCamera, SaveScreenshot, Show, XDMFReader)
from vtk.util.numpy_support import vtk_to_numpy


def parse(argv):
    parser = argparse.ArgumentParser(description="Render a Firn frame coloured by a field.")
    parser.add_argument("directory", help="the run's output directory (holding particles.xmf)")
    parser.add_argument("-o", "--output", help="PNG file (default DIRECTORY/FIELD.png)")
    parser.add_argument("--field", default="pressure", help="point array to colour by (default pressure)")
    parser.add_argument("--time", type=float, help="simulated time of the frame (default: the last)")
    parser.add_argument("--range", type=float, nargs=2, metavar=("MIN", "MAX"),
                        help="colour range (default: 1st to 99th percentile of the field)")
    parser.add_argument("--size", type=int, nargs=2, default=[1280, 800], metavar=("W", "H"))
    parser.add_argument("--point-size", type=float, default=3.0, help="point size in pixels")
    parser.add_argument("--opacity", type=float, default=1.0, help="particle opacity, 0 to 1 (default 1)")
    return parser.parse_args(argv)


def percentile_range(reader, time, field):
    """1st and 99th percentile of a point array at `time` (vectors and tensors by magnitude)."""
    reader.UpdatePipeline(time)
    data = servermanager.Fetch(reader)
    while data is not None and data.IsA("vtkMultiBlockDataSet"):
        data = data.GetBlock(0)
    values = vtk_to_numpy(data.GetPointData().GetArray(field)).astype(float)
    if values.ndim > 1:
        values = np.linalg.norm(values, axis=1)
    if values.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(values, [1, 99])
    return (float(lo), float(hi)) if hi > lo else (float(lo) - 0.5, float(lo) + 0.5)


def main(argv=None):
    args = parse(argv)
    # An absolute path: ParaView's XDMF readers misbehave on a bare file name.
    index = os.path.abspath(os.path.join(args.directory, "particles.xmf"))
    if not os.path.exists(index):
        print(f"render_paraview: no {index}", file=sys.stderr)
        return 1
    reader = XDMFReader(FileNames=[index])  # XDMF 2, as Firn writes it
    reader.UpdatePipelineInformation()
    steps = reader.TimestepValues
    times = [float(t) for t in steps] if hasattr(steps, "__len__") else [float(steps)]
    t = times[-1] if args.time is None else min(times, key=lambda x: abs(x - args.time))
    if args.field not in reader.PointData.keys():
        print(f"render_paraview: no point array {args.field!r} (have: {', '.join(reader.PointData.keys())})",
              file=sys.stderr)
        return 1

    view = GetActiveViewOrCreate("RenderView")
    view.ViewSize = args.size
    view.ViewTime = t
    GetAnimationScene().AnimationTime = t
    view.OrientationAxesVisibility = 0
    view.Background = [1.0, 1.0, 1.0]
    try:  # ParaView >= 5.10 uses palettes; without this the white background is ignored
        view.UseColorPaletteForBackground = 0
    except AttributeError:
        pass

    display = Show(reader, view)
    display.SetRepresentationType("Points")
    display.PointSize = args.point_size
    display.RenderPointsAsSpheres = 1
    display.Opacity = args.opacity
    ColorBy(display, ("POINTS", args.field))
    display.SetScalarBarVisibility(view, True)
    lut = GetColorTransferFunction(args.field)
    lut.ApplyPreset("Viridis (matplotlib)", True)
    lo, hi = args.range or percentile_range(reader, t, args.field)
    lut.RescaleTransferFunction(lo, hi)
    lut.AutomaticRescaleRangeMode = "Never"
    bar = GetScalarBar(lut, view)
    bar.Title = args.field + (" [Pa]" if args.field == "pressure" else "")
    bar.ComponentTitle = ""
    bar.TitleColor = [0.1, 0.1, 0.1]
    bar.LabelColor = [0.1, 0.1, 0.1]

    # Look along -z: right for 2-D runs (z = 0), a plain front view of 3-D ones.
    view.CameraPosition = [0, 0, 1]
    view.CameraFocalPoint = [0, 0, 0]
    view.CameraViewUp = [0, 1, 0]
    view.CameraParallelProjection = 1
    ResetCamera(view)
    Render(view)

    png = args.output or os.path.join(args.directory, args.field + ".png")
    SaveScreenshot(png, view, ImageResolution=args.size)
    print(f"{png}: {args.field} at t = {t:.6g} s, colour range [{lo:.4g}, {hi:.4g}] "
          f"({len(times)} frames in {index})")
    fx, fy, fz = view.CameraFocalPoint
    print(f"camera: focal {fx!r} {fy!r} {fz!r} parallel_scale {view.CameraParallelScale!r} "
          f"size {args.size[0]} {args.size[1]}")
    return 0


if __name__ == "__main__":
    status = main(sys.argv[1:])
    # Only on failure: sys.exit() under pvbatch ends in an X error (GLXBadContext) at teardown
    # and a non-zero status even after a successful render; falling off the end exits 0.
    if status:
        sys.exit(status)
