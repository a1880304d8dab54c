"""PyTorch references for spf-kernels' fused training ops (conv2d_bias_act_train,
upsample_nearest_cat), next to make_fixtures.py's (which this leaves untouched).

Run: PY spf-kernels/scripts/make_train_fixtures.py  (PY with spf-kernels/scripts/requirements.txt)
Writes spf-kernels/tests/fixtures/train.safetensors. Inputs are random float32 values (seeded);
outputs and gradients of the loss sum(y * gy) are computed by PyTorch in float64 and stored
rounded to float32. Keys "<case>.<tensor>"; the geometry is in the file's metadata (JSON) and
repeated in tests/fixtures.rs.
"""
import json
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

torch.manual_seed(16)
OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures")


def rnd(*shape):
    return torch.randn(*shape, dtype=torch.float32).double()


def record(tensors, name, inputs, y):
    gy = rnd(*y.shape)
    (y * gy).sum().backward()
    for k, v in inputs.items():
        tensors[f"{name}.{k}"] = v.detach().contiguous()
        tensors[f"{name}.d{k}"] = v.grad.detach().contiguous()
    tensors[f"{name}.y"] = y.detach().contiguous()
    tensors[f"{name}.gy"] = gy


t, meta = {}, {}
# act(conv2d(x, w, padding 1) + b); weights and bias ×2 so that relu6 clips at 6.
for name, act in [("cba_relu", F.relu), ("cba_relu6", F.relu6),
                  ("cba_leaky0.1", lambda v: F.leaky_relu(v, 0.1)), ("cba_silu", F.silu),
                  ("cba_none", lambda v: v)]:
    x = rnd(2, 6, 9, 10).requires_grad_()
    w = (2 * rnd(8, 6, 3, 3)).requires_grad_()
    b = (2 * rnd(8)).requires_grad_()
    record(t, name, dict(x=x, w=w, b=b), act(F.conv2d(x, w, b, padding=1)))
    meta[name] = dict(padding=[1, 1, 1, 1])
# cat([interpolate(a, size of s, nearest), s], 1)
for name, a_shape, s_shape in [("upcat_x2", (2, 3, 5, 7), (2, 4, 10, 14)),
                               ("upcat_any", (1, 2, 4, 6), (1, 3, 7, 13))]:
    a, s = rnd(*a_shape).requires_grad_(), rnd(*s_shape).requires_grad_()
    y = torch.cat([F.interpolate(a, size=s_shape[2:], mode="nearest"), s], 1)
    record(t, name, dict(a=a, s=s), y)
    meta[name] = dict(a=list(a_shape), s=list(s_shape))
save_file({k: v.float() for k, v in t.items()}, os.path.join(OUT, "train.safetensors"),
          metadata={"cases": json.dumps(meta)})
print("written", os.path.abspath(os.path.join(OUT, "train.safetensors")))
