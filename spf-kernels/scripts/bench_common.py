"""Timing helpers shared by the PyTorch peers of the spf benchmarks
(spf-kernels/scripts/bench_torch.py, spf-net/scripts/bench_model_torch.py): the median of
several runs after one warm-up, printed as one JSON line {"name", "torch_ms"}."""
import json
import statistics
import time


def median_ms(runs, f):
    f()
    ts = []
    for _ in range(runs):
        s = time.perf_counter()
        f()
        ts.append((time.perf_counter() - s) * 1e3)
    return statistics.median(ts)


def report(name, ms):
    print(json.dumps({"name": name, "torch_ms": round(ms, 3)}), flush=True)
