"""bench/bench_gpu_floor.py's counter: exact FLOPs and kernel counts of known ops (its GPU ceiling is
only as good as these)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import torch

_spec = importlib.util.spec_from_file_location("gpu_floor", Path(__file__).parents[1] / "bench" / "bench_gpu_floor.py")
gpu_floor = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gpu_floor)


def test_linear_and_conv_flops_and_kernels_are_exact():
    x, w, b = torch.randn(4, 3), torch.randn(5, 3), torch.randn(5)
    img, k = torch.randn(1, 1, 6, 6), torch.randn(2, 1, 3, 3)
    c = gpu_floor.KernelCounter()
    with c:
        y = torch.nn.functional.linear(x, w, b)  # t (a view) + addmm: one kernel, 2*4*3*5 FLOPs
        z = torch.nn.functional.conv2d(img, k)   # 2 x (2*4*4 outputs x 9 taps)
        y.view(-1).detach()                      # views and metadata launch nothing
    assert c.flops == 2 * 4 * 3 * 5 + 2 * (2 * 4 * 4) * 9
    assert c.kernels == 2 and c.syncs == 0 and z.shape == (1, 2, 4, 4)


def test_backward_kernels_and_host_syncs_are_counted():
    w = torch.randn(5, 3, requires_grad=True)
    x = torch.randn(4, 3)
    c = gpu_floor.KernelCounter()
    with c:
        loss = (x @ w.t()).sum()   # mm + sum
        loss.backward()            # the mm's weight gradient (2*4*3*5 FLOPs) and its helpers
        loss.item()                # one host sync
    assert c.flops == 2 * (2 * 4 * 3 * 5)  # forward mm + the one backward mm (x needs no gradient)
    assert c.syncs == 1 and c.kernels >= 3


def test_the_fused_onednn_linear_counts_as_its_matmul():
    x, w, b = torch.randn(7, 3), torch.randn(5, 3), torch.randn(5)
    c = gpu_floor.KernelCounter()
    with c:
        y = torch.ops.mkldnn._linear_pointwise(x, w, b, "relu", [], "")
    assert torch.allclose(y, torch.relu(x @ w.t() + b), atol=1e-5)
    assert c.flops == 2 * 7 * 3 * 5 and c.kernels == 1
