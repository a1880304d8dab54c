"""Timing helpers shared by the PyTorch peers of the spf benchmarks
(spf-kernels/scripts/bench_torch.py, spf-net/scripts/bench_model_torch.py): the median of
several runs after a warm-up of at least 0.3 s (one run at least: a fresh process's first
runs of an op also set up its thread pool and kernels), printed as one JSON line {"name", "torch_ms"};
and the serving mode of the Rust benches (`spf_kernels::bench`): with `--serve` a peer reads
filters from standard input, one per line, runs the timings each selects and prints
`{"end": true}`, so that `cargo xtask bench kernels` can time an op on both sides back to back
many times without a process start per timing.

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


def selected(filt, name):
    """Whether the timing `name` is selected by the filter `filt` (a substring; None: all)."""
    return filt is None or filt in name


def command_line_filter():
    """The first command-line argument that is not a flag, or None."""
    return next((a for a in sys.argv[1:] if not a.startswith("--")), None)


def run(body):
    """`body(filter)` once with the command line's filter, or with `--serve` once per line of
    standard input (an empty line selects every timing), each followed by `{"end": true}`."""
    if "--serve" not in sys.argv[1:]:
        body(command_line_filter())
        return
    for line in sys.stdin:
        body(line.strip())
        print(json.dumps({"end": True}), flush=True)
