"""PyTorch peer of `cargo run --release -p spf-net --example efficientnet_forward`: the same
encoder (stem, blocks, head conv; dynamic TF SAME padding), eval mode, no autograd, on the CPU
with the same thread count (RAYON_NUM_THREADS, else 2).

    python spf-net/scripts/bench_efficientnet_torch.py [VARIANT] [N C H W] [REPS]
"""

import os
import statistics
import sys
import time

import torch

import efficientnet_lite_pytorch as lite_pkg
import efficientnet_pytorch as b_pkg


def main():
    args = sys.argv[1:]
    variant = args[0] if args else "lite0"
    dims = [int(a) for a in args[1:5]] if len(args) >= 5 else [1, 4, 264, 352]
    reps = int(args[5]) if len(args) > 5 else 10
    threads = int(os.environ.get("RAYON_NUM_THREADS", "2"))
    torch.set_num_threads(threads)
    pkg = lite_pkg if "lite" in variant else b_pkg
    m = pkg.EfficientNet.from_name(f"efficientnet-{variant}", image_size=None)
    if dims[1] != 3:
        stem = m._conv_stem
        m._conv_stem = type(stem)(dims[1], stem.out_channels, kernel_size=3, stride=2, bias=False)
    m.eval()
    x = torch.sin(0.37 * torch.arange(dims[0] * dims[1] * dims[2] * dims[3], dtype=torch.float32))
    x = x.reshape(dims)

    def encoder(x):
        y = m._swish(m._bn0(m._conv_stem(x)))
        for b in m._blocks:
            y = b(y)
        return m._conv_head(y)

    with torch.no_grad():
        encoder(x)
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            encoder(x)
            times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    print(f"torch {variant} {dims} threads {threads}: median {statistics.median(times):.1f} ms, "
          f"min {times[0]:.1f} ms over {reps} runs")


if __name__ == "__main__":
    main()
