#!/usr/bin/env python3
"""Python peer of spf-footholds' reference-compatible mode.

Implements the authors' foothold extraction (`GFT.getContactPoints`) as the reference notes
(A2, /work/shared/docs/reference-notes.md) describe it: a straightforward loop over window
starts with numpy slices, big window 500 samples, small window 40, threshold 0.015 m:

    for each big window k: [500k, 500k+500)
        if 500k+500 < N-1: ref = mean(z[500k:500k+500])    (else keep the previous ref)
        for s in 500k ..= 500k+500:
            if s+40 >= N-1: stop
            w = z[s:s+40]
            contact if max(w)-min(w) < 0.015 and min(w) < ref -> store p[s]

Usage:  python3 reference_footholds.py OUT_DIR
reads OUT_DIR/trot.csv (written by `cargo run --release -p spf-footholds --example
export_bench_trot -- OUT_DIR`), times the extraction on all four feet (best of --repeats, wall and thread-CPU time),
compares the contacts with OUT_DIR/ours_reference.csv and the timing with OUT_DIR/ours.json,
and prints a JSON summary.
"""

import argparse
import json
import pathlib
import time

import numpy as np

LEGS = ["LF", "RF", "LH", "RH"]


def get_contact_points(p, big=500, small=40, ed=0.015):
    """Reference contacts of one foot: list of (sample index, position)."""
    z = p[:, 2]
    n = len(z)
    out = []
    ref = None
    k = 0
    while big * k < n:
        start = big * k
        if start + big < n - 1:
            ref = np.mean(z[start:start + big])
        for s in range(start, start + big + 1):
            if s + small >= n - 1:
                return out
            w = z[s:s + small]
            lo = np.min(w)
            if np.max(w) - lo < ed:
                if ref is None:
                    raise ValueError("trajectory shorter than one big window: reference undefined")
                if lo < ref:
                    out.append((s, p[s]))
        k += 1
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=pathlib.Path)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    data = np.loadtxt(args.out_dir / "trot.csv", delimiter=",", skiprows=1, dtype=np.float64)
    feet = [data[:, 1 + 3 * i: 4 + 3 * i] for i in range(4)]

    best_wall = best_cpu = float("inf")
    contacts = None
    for _ in range(args.repeats):
        t, c = time.perf_counter(), time.thread_time()
        contacts = [get_contact_points(f) for f in feet]
        best_wall = min(best_wall, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.thread_time() - c)

    theirs = [(leg, s) for leg, c in zip(LEGS, contacts) for s, _ in c]
    summary = {"samples_per_foot": int(data.shape[0]), "python_reference_wall_s": best_wall,
               "python_reference_cpu_s": best_cpu, "python_contacts": len(theirs)}

    ours_path = args.out_dir / "ours_reference.csv"
    if ours_path.exists():
        ours = []
        with open(ours_path) as fh:
            next(fh)
            for line in fh:
                leg, idx = line.strip().split(",")
                ours.append((leg, int(idx)))
        summary["rust_contacts"] = len(ours)
        summary["identical_contact_lists"] = ours == theirs
        summary["symmetric_difference"] = len(set(ours) ^ set(theirs))
    ours_json = args.out_dir / "ours.json"
    if ours_json.exists():
        ours_t = json.loads(ours_json.read_text())
        for name in ["reference_mode", "reference_mode_into", "reference_mode_indices",
                     "paper_rule", "paper_rule_into", "paper_rule_indices"]:
            summary[f"rust_{name}_cpu_s"] = ours_t[f"{name}_cpu_s"]
            summary[f"rust_{name}_wall_s"] = ours_t[f"{name}_wall_s"]
            summary[f"ratio_cpu_python_over_rust_{name}"] = best_cpu / ours_t[f"{name}_cpu_s"]
            summary[f"ratio_wall_python_over_rust_{name}"] = best_wall / ours_t[f"{name}_wall_s"]
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
