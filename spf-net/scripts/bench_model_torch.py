"""PyTorch peer of `cargo bench -p spf-net --bench model` (called by `cargo xtask bench
kernels`): the same SPF U-Net as spf-net's model.rs, for the `cpu` and the `paper` preset.

Encoder, tapped at strides 2…32 as spf-net's `tap_blocks` (the last block of each resolution
before stride 32, then the head conv before its batch norm), 4-channel stem, dynamic TF SAME
padding, no drop-connect:
- `cpu`: EfficientNet-Lite0 (efficientnet-lite-pytorch: ReLU6 as its `_swish`, no SE);
- `paper`: EfficientNet-B5 (efficientnet_pytorch: width 1.6, depth 2.2, SE, swish — the
  package's memory-efficient one —, BN eps 1e-3).
Decoder: bottleneck 1×1 → B, four stages nearest-upsample + concat + 2 × (conv3×3 +
LeakyReLU 0.01) with widths W, head conv3×3 → H, conv1×1 → 3, nearest resize to the input;
`cpu` B = 128, W = 128/64/32/16, H = 16; `paper` B = 2048, W = 1024/512/256/128, H = 64.
The encoder's unused head batch norm and classifier are dropped, so the parameter count (printed
on stderr) is comparable with the Rust one.

f32, NCHW, `SPF_BENCH_THREADS` threads (default 2, as the Rust bench). Forward: eval mode, no
autograd, batch 1 at the preset's frame size (cpu 180×240, and on one thread; paper 540×720).
Train step: train mode (batch statistics), cross-entropy + 0.02 · squared range error,
backward; cpu at batch 4 and 2 × 180×160, paper at batch 2 × 352×704 (its training crop).

    python spf-net/scripts/bench_model_torch.py [FILTER] [--serve]

runs the timings whose name contains FILTER (all without one; `cpu` skips the slow paper ones);
`--serve` reads filters from standard input (bench_common.run).
Prints one JSON object per line: {"name", "torch_ms"} (median; paper: of 3 runs)."""
import os
import sys
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

import efficientnet_lite_pytorch as lite_pkg
import efficientnet_pytorch as b_pkg

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "spf-kernels" / "scripts"))
from bench_common import median_ms, report, run, selected  # noqa: E402

THREADS = int(os.environ.get("SPF_BENCH_THREADS", "2"))
torch.set_num_threads(THREADS)
torch.manual_seed(0)

# preset: (encoder, bottleneck, decoder widths, head, frame, train crop, train batches, runs)
PRESETS = {
    "cpu": ("lite0", 128, [128, 64, 32, 16], 16, (180, 240), (180, 160), [4, 2], (7, 3)),
    "paper": ("b5", 2048, [1024, 512, 256, 128], 64, (540, 720), (352, 704), [2], (3, 3)),
}


class Spf(nn.Module):
    def __init__(self, variant, bottleneck, widths, head):
        super().__init__()
        pkg = lite_pkg if "lite" in variant else b_pkg
        m = pkg.EfficientNet.from_name(f"efficientnet-{variant}", image_size=None)
        stem = m._conv_stem
        m._conv_stem = type(stem)(4, stem.out_channels, kernel_size=3, stride=2, bias=False)
        # Not part of the SPF encoder (taps end at the head conv, before its batch norm).
        m._bn1 = nn.Identity()
        m._fc = nn.Identity()
        self.enc = m
        blocks = list(m._blocks)
        # The last block of each resolution before stride 32 (as spf-net's tap_blocks).
        self.taps = [i for i in range(len(blocks) - 1)
                     if blocks[i + 1]._depthwise_conv.stride[0] == 2][:4]
        chans = [blocks[i]._project_conv.out_channels for i in self.taps]
        chans.append(m._conv_head.out_channels)
        self.bottleneck = nn.Conv2d(chans[4], bottleneck, 1)
        c = bottleneck
        ups = []
        for i, w in enumerate(widths):
            ups.append(nn.ModuleList([nn.Conv2d(c + chans[3 - i], w, 3, padding=1),
                                      nn.Conv2d(w, w, 3, padding=1)]))
            c = w
        self.ups = nn.ModuleList(ups)
        self.head_conv = nn.Conv2d(c, head, 3, padding=1)
        self.head_out = nn.Conv2d(head, 3, 1)
        self.register_buffer("mean", torch.zeros(1, 4, 1, 1))
        self.register_buffer("inv_std", torch.ones(1, 4, 1, 1))

    def forward(self, x):
        h, w = x.shape[2:]
        m = self.enc
        y = m._swish(m._bn0(m._conv_stem((x - self.mean) * self.inv_std)))
        feats = []
        for i, b in enumerate(m._blocks):
            y = b(y)
            if len(feats) < 4 and i == self.taps[len(feats)]:
                feats.append(y)
        feats.append(m._conv_head(y))
        x = self.bottleneck(feats[4])
        for i, (a, b) in enumerate(self.ups):
            s = feats[3 - i]
            x = torch.cat([F.interpolate(x, size=s.shape[2:], mode="nearest"), s], 1)
            x = F.leaky_relu(a(x), 0.01)
            x = F.leaky_relu(b(x), 0.01)
        y = self.head_out(self.head_conv(x))
        return F.interpolate(y, size=(h, w), mode="nearest")


def bench(preset, wanted):
    variant, bottleneck, widths, head, (h, w), (ch, cw), batches, (fwd_runs, step_runs) = \
        PRESETS[preset]
    fwd = f"SPF {preset} model forward 1x4x{h}x{w}"
    names = [fwd] + ([fwd + " one thread"] if preset == "cpu" else [])
    steps = [(n, f"SPF {preset} model train step {n}x4x{ch}x{cw}") for n in batches]
    if not any(wanted(s) for s in names + [s for _, s in steps]):
        return
    net = Spf(variant, bottleneck, widths, head)
    params = sum(p.numel() for p in net.parameters())
    print(f"torch {preset} model: {params} parameters, {THREADS} threads", file=sys.stderr)
    net.eval()
    x = torch.rand(1, 4, h, w)
    with torch.inference_mode():
        if wanted(names[0]):
            report(names[0], median_ms(fwd_runs, lambda: net(x)))
        if len(names) > 1 and wanted(names[1]):
            # One frame per core: the filter's `--jobs 2` runs each frame on one thread.
            torch.set_num_threads(1)
            report(names[1], median_ms(fwd_runs, lambda: net(x)))
            torch.set_num_threads(THREADS)
    net.train()
    for n, name in steps:
        if not wanted(name):
            continue
        xb = torch.rand(n, 4, ch, cw)
        target = (torch.rand(n, ch, cw) > 0.5).long()
        label = 1 + 9 * torch.rand(n, 1, ch, cw)

        def step():
            net.zero_grad(set_to_none=True)
            y = net(xb)
            loss = F.cross_entropy(y[:, :2], target) + 0.02 * ((y[:, 2:] - label) ** 2).mean()
            loss.backward()

        report(name, median_ms(step_runs, step))


def main(filt):
    for preset in PRESETS:
        bench(preset, lambda name: selected(filt, name))


if __name__ == "__main__":
    run(main)
