"""PyTorch peer of `cargo bench -p spf-kernels --bench kernels` (called by `cargo xtask bench
kernels`): the same ops at the same shapes and the same U-Net probe, 2 threads, f32, NCHW.
Prints one JSON object per line: {"name", "torch_ms"} (median of several runs).
`bench_torch.py [FILTER] [--serve]`: only the timings whose name contains FILTER (as the Rust
bench); `--serve`: filters from standard input (bench_common.run)."""
import json
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F

from bench_common import median_ms, report, run, selected

torch.set_num_threads(2)
torch.manual_seed(0)


def same(k, s, n):
    out = -(-n // s)
    total = max((out - 1) * s + k - n, 0)
    return total // 2, total - total // 2


FILTER = None


def wanted(name):
    return selected(FILTER, name)


def conv(name, x, w, stride=1, pad=(0, 0, 0, 0), groups=1, runs=5):
    if not wanted(name):
        return
    x, w = torch.randn(*x), torch.randn(*w)
    t, b, l, r = pad
    with torch.inference_mode():
        if t == b == l == r:
            f = lambda: F.conv2d(x, w, stride=stride, padding=t, groups=groups)
        else:
            f = lambda: F.conv2d(F.pad(x, (l, r, t, b)), w, stride=stride, groups=groups)
        report(name, median_ms(runs, f))


LEVELS = [16, 32, 64, 128]


class Probe(nn.Module):
    """Same definition as `Probe` in spf-kernels/benches/kernels.rs."""

    def __init__(self, in_ch=4):
        super().__init__()
        enc, dec = [], []
        c = in_ch
        for o in LEVELS:
            enc.append(nn.ModuleList([nn.Conv2d(c, o, 3, padding=1), nn.Conv2d(o, o, 3, padding=1)]))
            c = o
        for o in reversed(LEVELS[:-1]):
            dec.append(nn.ModuleList([nn.Conv2d(c + o, o, 3, padding=1), nn.Conv2d(o, o, 3, padding=1)]))
            c = o
        self.enc, self.dec = nn.ModuleList(enc), nn.ModuleList(dec)
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x):
        skips, h = [], x
        for i, (a, b) in enumerate(self.enc):
            if i > 0:
                h = F.max_pool2d(h, 2)
            h = F.relu(b(F.relu(a(h))))
            skips.append(h)
        for (a, b), s in zip(self.dec, reversed(skips[:-1])):
            h = torch.cat([F.interpolate(h, size=s.shape[-2:], mode="nearest"), s], 1)
            h = F.relu(b(F.relu(a(h))))
        return self.head(h)


def main():
    conv("conv3x3 16->16 @352x704", (1, 16, 352, 704), (16, 16, 3, 3), pad=(1, 1, 1, 1))
    conv("conv3x3 48->16 @352x704", (1, 48, 352, 704), (16, 48, 3, 3), pad=(1, 1, 1, 1))
    conv("depthwise3x3 C=32 @176x352", (1, 32, 176, 352), (32, 1, 3, 3), pad=(1, 1, 1, 1), groups=32, runs=7)
    conv("depthwise5x5 s2 C=144 @88x176", (1, 144, 88, 176), (144, 1, 5, 5), stride=2,
         pad=same(5, 2, 88) + same(5, 2, 176), groups=144, runs=7)
    conv("depthwise5x5 C=1152 @11x22", (1, 1152, 11, 22), (1152, 1, 5, 5), pad=(2, 2, 2, 2), groups=1152, runs=11)
    with torch.inference_mode():
        name = "nearest x2 C=32 176x352->352x704"
        if wanted(name):
            x = torch.randn(1, 32, 176, 352)
            report(name, median_ms(7, lambda: F.interpolate(x, size=(352, 704), mode="nearest")))
        name = "max_pool2x2 C=16 @352x704"
        if wanted(name):
            x = torch.randn(1, 16, 352, 704)
            report(name, median_ms(7, lambda: F.max_pool2d(x, 2)))
        name = "cat 32+16 @352x704"
        if wanted(name):
            a, b = torch.randn(1, 32, 352, 704), torch.randn(1, 16, 352, 704)
            report(name, median_ms(7, lambda: torch.cat([a, b], 1)))
    net = Probe()
    name = "U-Net probe forward 1x4x352x704"
    if wanted(name):
        x = torch.randn(1, 4, 352, 704)
        with torch.inference_mode():
            report(name, median_ms(5, lambda: net(x)))
    name = "U-Net probe train step 2x4x176x352"
    if wanted(name):
        x, target = torch.randn(2, 4, 176, 352), torch.randn(2, 1, 176, 352)
        opt = torch.optim.SGD(net.parameters(), lr=1e-3)

        def step():
            opt.zero_grad()
            F.mse_loss(net(x), target).backward()
            opt.step()

        report(name, median_ms(5, step))
    print(json.dumps({"name": "probe parameters", "count": sum(p.numel() for p in net.parameters())}))


def with_filter(filt):
    global FILTER
    FILTER = filt
    main()


if __name__ == "__main__":
    run(with_filter)
