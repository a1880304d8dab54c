"""Python peer of `cargo bench -p spf-gp --bench support_surface`: the support surface of the same
synthetic 10-minute walk, built with scikit-learn tiles the way the reference code does it
(reference notes A3-A4, current version): 0.1 m GroundArray padded by 20 cells, disc dilation of
5 cells, 10 x 10-cell tiles every 2 cells (y-origin outer loop, x-origin inner loop), one
GaussianProcessRegressor per tile on integer cell indices with the tile mean subtracted.

    pip install -r spf-gp/bench/requirements.txt
    cargo bench -p spf-gp --bench support_surface          # writes target/spf-gp-bench/*.csv
    python spf-gp/bench/support_surface_sklearn.py target/spf-gp-bench

Two kernels:
- reference: RBF(1e-5 cells, fixed), alpha 1e-10, std of the latent f, std last-write-wins,
  elevation (sum of tile means + own height) / (count + occupied), unknown std = 2 * max;
- paper: ConstantKernel(1, fixed) * RBF(5 cells = 0.5 m, fixed) + WhiteKernel(2.25e-4, fixed),
  predictive variance, elevation mean / variance max over tiles (spf-gp's default).
Times only the map construction (grid + tiles + merge), not the CSV reading. Cross-checks the
result against spf-gp's maps (ours_<kernel>.csv) when they are present.
"""
import os
import sys
import time
import warnings

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

RES, PAD, TEST, TRAIN, STRIDE = 0.1, 20, 5, 10, 2


def ground_array(c):
    ix = np.floor(c[:, 0] / RES).astype(np.int64)
    iy = np.floor(c[:, 1] / RES).astype(np.int64)
    x0, y0 = ix.min() - PAD, iy.min() - PAD
    shape = (ix.max() - x0 + 1 + PAD, iy.max() - y0 + 1 + PAD)
    s = np.zeros(shape)
    n = np.zeros(shape)
    np.add.at(s, (ix - x0, iy - y0), c[:, 2])
    np.add.at(n, (ix - x0, iy - y0), 1.0)
    occ = n > 0
    g = np.where(occ, s / np.maximum(n, 1), 0.0)
    return g, occ, x0, y0


def dilate(occ):
    e = np.zeros_like(occ)
    X, Y = occ.shape
    for dx in range(-TEST, TEST + 1):
        for dy in range(-TEST, TEST + 1):
            if dx * dx + dy * dy <= TEST * TEST:
                src = occ[max(0, -dx):X - max(0, dx), max(0, -dy):Y - max(0, dy)]
                e[max(0, dx):X - max(0, -dx) or None, max(0, dy):Y - max(0, -dy) or None] |= src
    return e


def build(c, kernel_name):
    g, occ, x0, y0 = ground_array(c)
    e = dilate(occ)
    X, Y = g.shape
    total = np.zeros_like(g)
    count = np.zeros_like(g)
    var = np.full_like(g, np.nan)
    if kernel_name == "reference":
        kernel = RBF(length_scale=[1e-5, 1e-5], length_scale_bounds="fixed")
    else:
        kernel = (ConstantKernel(1.0, "fixed") * RBF(length_scale=5.0, length_scale_bounds="fixed")
                  + WhiteKernel(2.25e-4, "fixed"))
    tiles = 0
    for yg in range(0, Y, STRIDE):
        for xg in range(0, X, STRIDE):
            t_occ = occ[xg:xg + TRAIN, yg:yg + TRAIN]
            if not t_occ.any():
                continue
            tiles += 1
            tr = np.argwhere(t_occ)
            z = g[xg:xg + TRAIN, yg:yg + TRAIN][t_occ]
            prior = z.mean()
            te = np.argwhere(e[xg:xg + TRAIN, yg:yg + TRAIN])
            gp = GaussianProcessRegressor(kernel=kernel, alpha=1e-10, optimizer=None,
                                          normalize_y=False)
            gp.fit(tr.astype(float), z - prior)
            mean, std = gp.predict(te.astype(float), return_std=True)
            gx, gy = te[:, 0] + xg, te[:, 1] + yg
            total[gx, gy] += mean + prior
            count[gx, gy] += 1
            if kernel_name == "reference":
                var[gx, gy] = std ** 2
            else:
                var[gx, gy] = np.fmax(var[gx, gy], std ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        if kernel_name == "reference":
            elev = (total + g) / (count + occ)
        else:
            elev = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    elev[count == 0] = np.nan
    return elev, var, x0, y0, tiles


def compare(path, elev, var, x0, y0):
    if not os.path.exists(path):
        return
    d = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    i = d[:, 0].astype(np.int64) - x0
    j = d[:, 1].astype(np.int64) - y0
    ok = (i >= 0) & (j >= 0) & (i < elev.shape[0]) & (j < elev.shape[1])
    de = np.abs(elev[i[ok], j[ok]] - d[ok, 2])
    dv = np.abs(var[i[ok], j[ok]] - d[ok, 3])
    print(f"  cross-check vs {os.path.basename(path)}: {len(d)} cells ours, "
          f"{int(np.isfinite(elev).sum())} theirs, max |d elevation| = {np.nanmax(de):.2e} m, "
          f"max |d variance| = {np.nanmax(dv):.2e} m^2")


def main():
    folder = sys.argv[1] if len(sys.argv) > 1 else "target/spf-gp-bench"
    kernels = sys.argv[2:] or ["paper", "reference"]
    c = np.loadtxt(os.path.join(folder, "footholds_10min.csv"), delimiter=",", skiprows=1)
    warnings.filterwarnings("ignore")
    for k in kernels:
        t0 = time.perf_counter()
        elev, var, x0, y0, tiles = build(c, k)
        ms = (time.perf_counter() - t0) * 1e3
        print(f"{k}: {len(c)} footholds, {tiles} tiles, {int(np.isfinite(elev).sum())} cells, "
              f"{ms:.0f} ms")
        compare(os.path.join(folder, f"ours_{k}.csv"), elev, var, x0, y0)


if __name__ == "__main__":
    main()
