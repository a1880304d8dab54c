"""PyTorch peer of `cargo bench -p spf-net --bench model` (called by `cargo xtask bench
kernels`): the `cpu` SPF model — EfficientNet-Lite0 (efficientnet-lite-pytorch: ReLU6 as its `_swish`, 4-channel stem,
dynamic TF SAME padding) tapped at strides 2…32, and the same decoder as spf-net's model.rs
(bottleneck 1×1 → 128, four stages nearest-upsample + concat + 2 × (conv3×3 + LeakyReLU 0.01)
with widths 128/64/32/16, head conv3×3 16 → conv1×1 3, nearest resize to the input). 2 threads,
f32, NCHW. Forward: eval mode, no autograd, 1×4×180×240. Train step: train mode (batch
statistics), cross-entropy + 0.02 · weighted squared range error, backward, batch 4×4×180×160
and the standard pipeline's 2×4×180×160.
Prints one JSON object per line: {"name", "torch_ms"} (median)."""
import sys
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

import efficientnet_lite_pytorch as lite_pkg

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "spf-kernels" / "scripts"))
from bench_common import median_ms, report  # noqa: E402

torch.set_num_threads(2)
torch.manual_seed(0)

WIDTHS = [128, 64, 32, 16]
HEAD = 16


class Spf(nn.Module):
    def __init__(self):
        super().__init__()
        m = lite_pkg.EfficientNet.from_name("efficientnet-lite0", image_size=None)
        stem = m._conv_stem
        m._conv_stem = type(stem)(4, stem.out_channels, kernel_size=3, stride=2, bias=False)
        self.enc = m
        blocks = list(m._blocks)
        # The last block of each resolution before stride 32 (as spf-net's tap_blocks).
        self.taps = [i for i in range(len(blocks) - 1)
                     if blocks[i + 1]._depthwise_conv.stride[0] == 2][:4]
        chans = [blocks[i]._project_conv.out_channels for i in self.taps]
        chans.append(m._conv_head.out_channels)
        self.bottleneck = nn.Conv2d(chans[4], WIDTHS[0], 1)
        c = WIDTHS[0]
        ups = []
        for i, w in enumerate(WIDTHS):
            ups.append(nn.ModuleList([nn.Conv2d(c + chans[3 - i], w, 3, padding=1),
                                      nn.Conv2d(w, w, 3, padding=1)]))
            c = w
        self.ups = nn.ModuleList(ups)
        self.head_conv = nn.Conv2d(c, HEAD, 3, padding=1)
        self.head_out = nn.Conv2d(HEAD, 3, 1)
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


def main():
    net = Spf()
    net.eval()
    x = torch.rand(1, 4, 180, 240)
    with torch.inference_mode():
        report("SPF cpu model forward 1x4x180x240", median_ms(7, lambda: net(x)))
        torch.set_num_threads(1)
        report("SPF cpu model forward 1x4x180x240 one thread", median_ms(7, lambda: net(x)))
        torch.set_num_threads(2)
    net.train()
    # The preset's crops, and the standard pipeline's full-row crops (as benches/model.rs).
    for n, h, w in [(4, 180, 160), (2, 180, 160)]:
        xb = torch.rand(n, 4, h, w)
        target = (torch.rand(n, h, w) > 0.5).long()
        label = 1 + 9 * torch.rand(n, 1, h, w)

        def step():
            net.zero_grad(set_to_none=True)
            y = net(xb)
            loss = F.cross_entropy(y[:, :2], target) + 0.02 * ((y[:, 2:] - label) ** 2).mean()
            loss.backward()

        report(f"SPF cpu model train step {n}x4x{h}x{w}", median_ms(3, step))


if __name__ == "__main__":
    main()
