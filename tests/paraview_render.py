#!/usr/bin/env python3
"""Render a Firn frame with postprocess/render_paraview.py, headless, and check that the PNG
shows the particles where they are.

    paraview_render.py FIRN SCENE WORKDIR [--ranks N]

Runs SCENE (a 2-D one) on N ranks into WORKDIR/out, renders its last frame with
`xvfb-run pvbatch render_paraview.py` to WORKDIR/render.png and checks the image against the
frame's particle positions, projected with the camera that render_paraview.py prints (parallel
projection along -z: the image's centre is the focal point, its height 2 * parallel_scale):

  background  the image's most common colour; a pixel is coloured when one of its channels
              differs from it by more than 0.1
  hits        at least 95 % of the particles have a coloured pixel within 2 px of their
              projected position
  box         the particles' projected bounding box widened by the point radius + 2 px (the
              scalar bar and its labels lie outside it): its coloured pixels per particle are
              0.25 to 4 times a point's disc (pi (point_size / 2)^2; 2-D points do not
              overlap), at most 2 % of them are farther than the point radius + 2 px from
              every particle, and they span the particles' box to within that much
  image       at least 80 % of the whole image is background

Then it renders the same frame with --opacity 0 (no particles, only the scalar bar), and the
check must reject that image: the check is known to be able to fail. Exit 77 (CTest
"skipped") without pvbatch or xvfb-run: `apt-get install paraview python3-paraview xvfb xauth`.
"""
import argparse
import math
import os
import re
import shutil
import subprocess
import sys

import matplotlib.image
import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import firn_frames  # noqa: E402
import firn_run  # noqa: E402

RENDER = os.path.join(HERE, "..", "postprocess", "render_paraview.py")
POINT_SIZE = 3.0
# -noreset: by default Xvfb resets when its last client disconnects, and pvbatch connects three
# times in a row; a connection made during such a reset fails ("bad X server connection",
# SIGABRT): 6 of 76 renders here on a loaded machine, 0 of 50 with -noreset.
XVFB = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24 -noreset"]
CAMERA = re.compile(r"^camera: focal (\S+) (\S+) (\S+) parallel_scale (\S+) size (\d+) (\d+)$", re.M)
RENDERED = re.compile(r": \S+ at t = (\S+) s,")


def render(out, png, extra, timeout=300):
    """render_paraview.py on the run's last frame; returns (focal x, y, parallel scale, W, H, t)."""
    cmd = XVFB + ["pvbatch", "--force-offscreen-rendering", RENDER, out, "-o", png,
                  "--point-size", str(POINT_SIZE)] + extra
    p, _ = firn_run.run(cmd, timeout)
    m, t = CAMERA.search(p.stdout), RENDERED.search(p.stdout)
    if p.returncode != 0 or not m or not t or not os.path.exists(png):
        print("FAIL: render_paraview.py did not render (no PNG, or no camera line)")
        if p.returncode == 0:
            print("--- stdout\n" + p.stdout[-3000:] + "\n--- stderr\n" + p.stderr[-3000:])
        sys.exit(1)
    fx, fy, _, scale = (float(m.group(i)) for i in range(1, 5))
    return fx, fy, scale, int(m.group(5)), int(m.group(6)), float(t.group(1))


def check_image(png, position, camera):
    """The failures (empty if the PNG shows the particles) and the measured numbers."""
    fx, fy, scale, width, height, _ = camera
    image = matplotlib.image.imread(png)[..., :3].astype(float)
    if image.shape[:2] != (height, width):
        return [f"image is {image.shape[1]}x{image.shape[0]}, the camera says {width}x{height}"], {}
    colours, counts = np.unique(image.reshape(-1, 3), axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    coloured = np.abs(image - background).max(axis=2) > 0.1

    # Projected particle centres (column, row from the top), and a mask of their neighbourhoods.
    px_per_m = height / (2.0 * scale)
    col = np.floor(width / 2 + (position[:, 0] - fx) * px_per_m).astype(int)
    row = np.floor(height / 2 - (position[:, 1] - fy) * px_per_m).astype(int)
    reach = int(math.ceil(POINT_SIZE / 2)) + 2
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)  # outside: not drawn
    c, r = col[inside] + reach, row[inside] + reach
    padded = np.pad(coloured, reach)
    near = np.zeros_like(padded)
    hit = np.zeros(len(col), bool)
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            if abs(dr) <= 2 and abs(dc) <= 2:
                hit[inside] |= padded[r + dr, c + dc]
            if dr * dr + dc * dc <= reach * reach:
                near[r + dr, c + dc] = True
    near = near[reach:-reach, reach:-reach]

    c0, c1 = max(col.min() - reach, 0), min(col.max() + reach, width - 1)
    r0, r1 = max(row.min() - reach, 0), min(row.max() + reach, height - 1)
    in_box = coloured[r0:r1 + 1, c0:c1 + 1]
    stray = in_box & ~near[r0:r1 + 1, c0:c1 + 1]
    disc = math.pi * (POINT_SIZE / 2) ** 2
    m = {"particles": len(col), "hits": hit.mean(), "box_px_per_particle": in_box.sum() / len(col),
         "stray": stray.sum() / max(in_box.sum(), 1), "coloured_image": coloured.mean(),
         "background": tuple(round(float(c), 3) for c in background),
         "particle_box": (int(col.min()), int(row.min()), int(col.max()), int(row.max()))}
    failures = []
    if m["hits"] < 0.95:
        failures.append(f"{m['hits']:.1%} of the particles are drawn at their position (need 95 %)")
    if not 0.25 * disc <= m["box_px_per_particle"] <= 4 * disc:
        failures.append(f"{m['box_px_per_particle']:.2f} coloured px per particle in the particles' box "
                        f"(need {0.25 * disc:.2f} to {4 * disc:.2f})")
    if m["stray"] > 0.02:
        failures.append(f"{m['stray']:.1%} of the coloured pixels in the box are away from every particle")
    if in_box.any():
        rows, cols = np.nonzero(in_box)
        m["coloured_box"] = (int(c0 + cols.min()), int(r0 + rows.min()), int(c0 + cols.max()), int(r0 + rows.max()))
        off = max(abs(a - b) for a, b in zip(m["coloured_box"], m["particle_box"]))
        if off > reach:
            failures.append(f"coloured box {m['coloured_box']} is {off} px off the particles' {m['particle_box']}")
    if m["coloured_image"] > 0.2:
        failures.append(f"{m['coloured_image']:.1%} of the image is not background (at most 20 %)")
    return failures, m


def report(name, m):
    print(f"{name}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in m.items()))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("firn")
    parser.add_argument("scene")
    parser.add_argument("workdir")
    parser.add_argument("--ranks", type=int, default=1)
    args = parser.parse_args(argv)
    missing = [tool for tool in ("pvbatch", "xvfb-run") if shutil.which(tool) is None]
    if missing:
        print(f"SKIP: {' and '.join(missing)} not found")
        return 77

    shutil.rmtree(args.workdir, ignore_errors=True)
    os.makedirs(args.workdir)
    out = os.path.join(args.workdir, "out")
    firn_run.run_or_exit(firn_run.firn_command(args.firn, args.ranks, [args.scene, "--output", out]), 600)
    last = firn_frames.list_frames(out)[-1]
    position = np.asarray(firn_frames.load_frame(last.path)["position"], float)

    failures = []
    png = os.path.join(args.workdir, "render.png")
    camera = render(out, png, [])
    if not math.isclose(camera[5], last.time, rel_tol=1e-5):  # printed with 6 digits
        failures.append(f"rendered t = {camera[5]!r}, the last frame is at t = {last.time!r}")
    problems, m = check_image(png, position, camera)
    report(png, m)
    failures += problems

    blank = os.path.join(args.workdir, "blank.png")
    problems, m = check_image(blank, position, render(out, blank, ["--opacity", "0"]))
    report(blank, m)
    if problems:
        print("the check rejects the render with --opacity 0:", "; ".join(problems))
    else:
        failures.append("the check accepted a render with --opacity 0 (no particles visible)")
    return firn_run.verdict(failures)


if __name__ == "__main__":
    sys.exit(main())
