"""Reference outputs of PyTorch for the spf-kernels tests.

Run: /work/venv-torch/bin/python spf-kernels/scripts/make_fixtures.py
Writes spf-kernels/tests/fixtures/{conv,fused,resize,pool}.safetensors. Inputs are random float32
values (seeded); every output and gradient is computed by PyTorch in float64 from those inputs
and stored rounded to float32 (keeps each file < 300 KB). Gradients are of the loss sum(y * gy) with a random gy.
Keys: "<case>.<tensor>"; geometry per case is in the file's metadata (JSON).
"""
import json
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file as _save


def save_file(tensors, path, metadata):
    _save({k: v.float() for k, v in tensors.items()}, path, metadata=metadata)

torch.manual_seed(6)
OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures")
os.makedirs(OUT, exist_ok=True)


def rnd(*shape):
    return torch.randn(*shape, dtype=torch.float32).double()


def conv_case(tensors, meta, name, x_shape, w_shape, stride, dilation, pad_tblr, groups):
    x, w = rnd(*x_shape).requires_grad_(), rnd(*w_shape).requires_grad_()
    t, b, l, r = pad_tblr
    y = F.conv2d(F.pad(x, (l, r, t, b)), w, stride=stride, dilation=dilation, groups=groups)
    gy = rnd(*y.shape)
    (y * gy).sum().backward()
    for k, v in dict(x=x, w=w, y=y, gy=gy, dx=x.grad, dw=w.grad).items():
        tensors[f"{name}.{k}"] = v.detach().contiguous()
    meta[name] = dict(stride=list(stride), dilation=list(dilation), padding=list(pad_tblr), groups=groups)


conv, conv_meta = {}, {}
conv_case(conv, conv_meta, "asym_pad", (2, 3, 9, 11), (5, 3, 3, 3), (1, 1), (1, 1), (1, 2, 0, 1), 1)
conv_case(conv, conv_meta, "stride2", (1, 4, 10, 13), (6, 4, 3, 3), (2, 2), (1, 1), (1, 1, 1, 1), 1)
conv_case(conv, conv_meta, "dilation2", (1, 3, 12, 9), (4, 3, 3, 3), (1, 1), (2, 2), (2, 2, 2, 2), 1)
conv_case(conv, conv_meta, "groups2_stride21", (2, 4, 7, 8), (6, 2, 3, 3), (2, 1), (1, 1), (1, 1, 1, 1), 2)
conv_case(conv, conv_meta, "pointwise", (1, 8, 5, 6), (3, 8, 1, 1), (1, 1), (1, 1), (0, 0, 0, 0), 1)
conv_case(conv, conv_meta, "kernel5x3_odd", (1, 2, 11, 7), (3, 2, 5, 3), (1, 1), (1, 1), (2, 2, 1, 1), 1)
conv_case(conv, conv_meta, "wide_remainders", (1, 5, 6, 53), (7, 5, 3, 3), (1, 1), (1, 1), (1, 1, 1, 1), 1)
# Depthwise (groups = C = Cout), TF "SAME" padding.
conv_case(conv, conv_meta, "dw3_same", (1, 8, 13, 21), (8, 1, 3, 3), (1, 1), (1, 1), (1, 1, 1, 1), 8)
conv_case(conv, conv_meta, "dw5_s2_same", (2, 8, 14, 20), (8, 1, 5, 5), (2, 2), (1, 1), (1, 2, 1, 2), 8)
conv_case(conv, conv_meta, "dw3_s2_same", (1, 6, 9, 12), (6, 1, 3, 3), (2, 2), (1, 1), (1, 1, 0, 1), 6)
save_file(conv, os.path.join(OUT, "conv.safetensors"), metadata={"cases": json.dumps(conv_meta)})

fused, fused_meta = {}, {}
for name, act in [("relu", F.relu), ("relu6", F.relu6), ("leaky0.1", lambda v: F.leaky_relu(v, 0.1)),
                  ("silu", F.silu), ("none", lambda v: v)]:
    x, w, b = rnd(1, 6, 9, 10), rnd(8, 6, 3, 3), rnd(8)
    y = act(F.conv2d(x, w, b, padding=1) * 2.0)  # ×2 so relu6 clips
    # the ×2 is folded into the weights and bias stored below
    fused[f"{name}.x"], fused[f"{name}.w"], fused[f"{name}.b"], fused[f"{name}.y"] = x, 2 * w, 2 * b, y
    fused_meta[name] = dict(padding=[1, 1, 1, 1])
save_file(fused, os.path.join(OUT, "fused.safetensors"), metadata={"cases": json.dumps(fused_meta)})

resize, resize_meta = {}, {}
for name, mode, ac, size in [("nearest_x2", "nearest", None, (10, 14)), ("nearest_any", "nearest", None, (8, 9)),
                             ("nearest_down", "nearest", None, (3, 4)),
                             ("bilinear_up", "bilinear", False, (8, 11)), ("bilinear_up_ac", "bilinear", True, (8, 11)),
                             ("bilinear_down", "bilinear", False, (3, 4)), ("bilinear_down_ac", "bilinear", True, (3, 4))]:
    x = rnd(2, 3, 5, 7).requires_grad_()
    y = F.interpolate(x, size=size, mode=mode, align_corners=ac)
    gy = rnd(*y.shape)
    (y * gy).sum().backward()
    for k, v in dict(x=x, y=y, gy=gy, dx=x.grad).items():
        resize[f"{name}.{k}"] = v.detach().contiguous()
    resize_meta[name] = dict(mode=mode, align_corners=bool(ac), size=list(size))
save_file(resize, os.path.join(OUT, "resize.safetensors"), metadata={"cases": json.dumps(resize_meta)})

pool, pool_meta = {}, {}
for name, kind, k, s, p, shape in [("max2", "max", 2, 2, 0, (2, 3, 9, 10)), ("max3_s2_p1", "max", 3, 2, 1, (1, 2, 9, 11)),
                                   ("avg2", "avg", 2, 2, 0, (2, 3, 9, 10)), ("avg3_s1_p1", "avg", 3, 1, 1, (1, 2, 7, 8))]:
    x = rnd(*shape).requires_grad_()
    f = F.max_pool2d if kind == "max" else F.avg_pool2d
    y = f(x, k, s, p)
    gy = rnd(*y.shape)
    (y * gy).sum().backward()
    for kk, v in dict(x=x, y=y, gy=gy, dx=x.grad).items():
        pool[f"{name}.{kk}"] = v.detach().contiguous()
    pool_meta[name] = dict(kind=kind, k=k, stride=s, pad=p)
save_file(pool, os.path.join(OUT, "pool.safetensors"), metadata={"cases": json.dumps(pool_meta)})
print("fixtures written to", os.path.abspath(OUT))
