"""Timing helpers shared by the PyTorch peers of the spf benchmarks
(spf-kernels/scripts/bench_torch.py, spf-net/scripts/bench_model_torch.py): the median of
several runs after a warm-up of at least 0.3 s (one run at least: a fresh process's first
runs of an op also set up its thread pool and kernels), printed as one JSON line {"name", "torch_ms"}.

Importing it sets glibc's allocator as the Rust benches do (`spf_kernels::memory::
keep_freed_memory`: no mmap for large blocks, no trimming; `SPF_KEEP_FREED_MEMORY=0` turns it
off on both sides). Without it a fresh PyTorch process pays page faults and zeroing on every
large tensor until glibc's dynamic mmap threshold has grown (a first depthwise 3x3 C=32
@176x352 took 20 ms, 2.0 ms with it), and the ratios would depend on which ops ran before."""
import ctypes
import json
import os
import statistics
import sys
import time


def keep_freed_memory():
    """glibc mallopt(M_MMAP_MAX, 0) and mallopt(M_TRIM_THRESHOLD, max); True when set."""
    if os.environ.get("SPF_KEEP_FREED_MEMORY") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_max = -1, -4
    return bool(libc.mallopt(m_mmap_max, 0)) and bool(libc.mallopt(m_trim_threshold, 2**31 - 1))


FREED_MEMORY_KEPT = keep_freed_memory()
print(f"PyTorch peer: freed memory kept: {FREED_MEMORY_KEPT}", file=sys.stderr)


WARMUP_S = 0.3


def median_ms(runs, f):
    start = time.perf_counter()
    f()
    while time.perf_counter() - start < WARMUP_S:
        f()
    ts = []
    for _ in range(runs):
        s = time.perf_counter()
        f()
        ts.append((time.perf_counter() - s) * 1e3)
    return statistics.median(ts)


def report(name, ms):
    print(json.dumps({"name": name, "torch_ms": round(ms, 3)}), flush=True)
