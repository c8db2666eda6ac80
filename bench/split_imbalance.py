#!/usr/bin/env python3
"""The particle imbalance Firn's split would have on many ranks, from a frame's positions.

    bench/split_imbalance.py FRAME.h5 [FRAME.h5 ...] --scene SCENE.toml [--set KEY=VALUE ...]
                             [--grids 2x1x1 2x2x2 8x4x2 20x10x5 10x10x10] [--refine R]

For each process grid, cuts the slabs along each axis as domain.balance = "particles" does
(src/grid.cpp balanced_split on the owner-node counts of every node plane, at least ghost width +
1 nodes per slab), at the frame's own positions: the best split a rebalance could choose at that
moment. Prints max/mean particles per rank (the wall time of a step follows the largest rank),
and the share of ranks without particles. The split is a tensor product (PETSc's DMDA: one set
of cuts per axis), so it balances each axis's marginal counts, not the particles of each box: a
body that is not box-shaped (a tilted slab, a heap after an impact) leaves boxes empty and others
full. --refine R cuts on a grid R times finer than the frame's (the scene scaled up to
cell_size / R, with the frame's flow): on the coarse grid itself, 1000 ranks would be slabs of
a node plane or two, and their granularity, not the shape, would decide. The last line is
machine-readable. Reads the domain from the scene (firn --check prints the
grid; here the scene's [domain] lower and cell_size with the quadratic kernel's one padding node).
"""
import argparse
import os
import subprocess
import sys

import h5py
import numpy as np

HERE = os.path.dirname(os.path.realpath(__file__))
ROOT = os.path.join(HERE, "..")


def balanced_split(weight, parts, min_size):
    """src/grid.cpp balanced_split, line for line: slab sizes of nearly equal weight."""
    n = len(weight)
    if parts < 1 or n < parts * min_size:
        return None
    below = np.concatenate([[0.0], np.cumsum(weight)])
    total = below[n]
    sizes, start = [], 0
    for k in range(parts - 1):
        lo, hi = start + min_size, n - (parts - 1 - k) * min_size
        end = lo
        if total > 0:
            while end < hi and below[end] < total * (k + 1) / parts:
                end += 1
        else:
            end = min(max(n * (k + 1) // parts, lo), hi)
        sizes.append(end - start)
        start = end
    sizes.append(n - start)
    return sizes


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frames", nargs="+")
    ap.add_argument("--scene", default=os.path.join(ROOT, "inputs", "snow_slab_large.toml"))
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--firn", default=os.path.join(ROOT, "build", "firn"))
    ap.add_argument("--grids", nargs="+", default=["2x1x1", "2x2x2", "8x4x2", "20x10x5", "10x10x10"])
    ap.add_argument("--refine", type=int, default=1)
    args = ap.parse_args()
    check = subprocess.run([args.firn, args.scene, "--check"] + sum((["--set", s] for s in args.set), []),
                           capture_output=True, text=True, check=True).stdout
    line = next(l for l in check.splitlines() if l.startswith("grid "))
    nodes = [int(n) for n in line.split(" nodes")[0][5:].split(" x ")]
    cell = float(line.rsplit("cell size ", 1)[1].split()[0])
    pad = int(line.split("including ")[1].split()[0])
    # The domain's lower corner: the scene's [domain] lower (firn --check does not print it).
    import tomllib
    with open(args.scene, "rb") as fh:
        lower = np.array(tomllib.load(fh)["domain"]["lower"], float)
    dim = len(nodes)
    # The grid R times finer: as many cells per axis times R, the same padding.
    cell /= args.refine
    nodes = [(n - 1 - 2 * pad) * args.refine + 1 + 2 * pad for n in nodes]
    fields = []
    print("%-28s %-9s %6s %8s %8s" % ("frame", "grid", "ranks", "max/mean", "empty"))
    for path in args.frames:
        with h5py.File(path, "r") as f:
            x = f["particles/position"][...].reshape(-1, dim)
            t = float(f.attrs["time"])
        # Owner node: base + 1 of the quadratic stencil, base = floor(xg - 1/2).
        xg = (x - lower[:dim]) / cell + pad
        owner = np.floor(xg - 0.5).astype(int) + 1
        for spec in args.grids:
            procs = [int(p) for p in spec.split("x")][:dim]
            edges = []
            for d in range(dim):
                counts = np.bincount(owner[:, d], minlength=nodes[d]).astype(float)
                sizes = balanced_split(counts, procs[d], pad + 1)
                edges.append(np.cumsum(sizes)[:-1])
            box = [np.searchsorted(edges[d], owner[:, d], side="right") for d in range(dim)]
            flat = np.ravel_multi_index(box, procs)
            per_rank = np.bincount(flat, minlength=int(np.prod(procs)))
            ratio = per_rank.max() / per_rank.mean()
            empty = float(np.mean(per_rank == 0))
            print("%-28s %-9s %6d %8.3f %7.1f%%" % ("%s (t=%.2f)" % (os.path.basename(path), t), spec,
                                                 per_rank.size, ratio, 100 * empty))
            fields.append("t%.2f_%s=%.4f" % (t, spec, ratio))
    print("split_imbalance: " + " ".join(fields))
    return 0


if __name__ == "__main__":
    sys.exit(main())
