#!/usr/bin/env python3
"""Plot a Firn run's diagnostics.csv: energies, momentum, time step and maximum speed
against simulated time, as one PNG.

    plot_diagnostics.py OUTPUT_DIR [-o FILE.png] [--title TEXT]

OUTPUT_DIR is the run's output directory (the one holding diagnostics.csv); the PNG goes to
OUTPUT_DIR/diagnostics.png unless -o says otherwise. Needs numpy and matplotlib (Debian:
python3-numpy python3-matplotlib; they import in /usr/bin/python3). Draws without a display
(Agg backend). Works while the run is still going: it plots the rows written so far.
"""

import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
import firn_frames  # noqa: E402


def plot(d, title):
    """A 2 x 2 figure of the structured diagnostics array `d`."""
    t = d["time"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)

    energies = ax[0, 0]
    total = np.zeros_like(t)
    for name, label in [("kinetic_energy", "kinetic"), ("elastic_energy", "elastic"),
                        ("gravitational_energy", "gravitational")]:
        energies.plot(t, d[name], label=label)
        total = total + d[name]
    energies.plot(t, total, "k--", label="total")
    energies.set_ylabel("energy [J] (2-D: J/m)")
    energies.set_title("energies")
    energies.legend(fontsize="small")

    momentum = ax[0, 1]
    for axis in "xyz":
        column = "momentum_" + axis
        if column in d.dtype.names:
            momentum.plot(t, d[column], label=axis)
    momentum.set_ylabel("momentum [kg m/s] (2-D: per m)")
    momentum.set_title("total momentum")
    momentum.legend(fontsize="small")

    step = ax[1, 0]
    taken = d["dt"] > 0  # the step-0 row has dt = 0
    step.plot(t[taken], d["dt"][taken], ".", markersize=2)
    if taken.any():
        step.set_yscale("log")
    step.set_ylabel("dt [s]")
    step.set_title("time step")

    speed = ax[1, 1]
    speed.plot(t, d["max_speed"])
    speed.set_ylabel("max particle speed [m/s]")
    speed.set_title("maximum speed")

    for a in ax[1]:
        a.set_xlabel("time [s]")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    last = d[-1]
    fig.suptitle(f"{title}: {len(d)} rows, step {last['step']}, t = {last['time']:.6g} s, "
                 f"{last['particles']} particles")
    fig.tight_layout()
    return fig


def main(argv=None):
    parser = argparse.ArgumentParser(description="Plot a Firn run's diagnostics.csv to a PNG.")
    parser.add_argument("directory", help="the run's output directory (holding diagnostics.csv)")
    parser.add_argument("-o", "--output", help="PNG file (default DIRECTORY/diagnostics.png)")
    parser.add_argument("--title", help="figure title (default: the directory name)")
    args = parser.parse_args(argv)

    d = firn_frames.load_diagnostics(args.directory)
    if len(d) == 0:
        print(f"plot_diagnostics: {args.directory}/diagnostics.csv has no rows yet", file=sys.stderr)
        return 1
    title = args.title or os.path.basename(os.path.normpath(os.path.abspath(args.directory)))
    fig = plot(d, title)
    png = args.output or os.path.join(args.directory, "diagnostics.png")
    fig.savefig(png, dpi=110)
    print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
