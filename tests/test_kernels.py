"""The learner's products by torch's BLAS or by oneDNN (akgvp.kernels): the same products, never a
changed gradient, dtype or device, and the same learning either way."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from akgvp import kernels

BACKENDS = kernels.available()


@pytest.fixture
def backend(request):
    with kernels.using(request.param):
        yield request.param


def _close(a, b):
    scale = float(b.abs().max()) + 1e-12
    assert a.shape == b.shape and a.dtype == b.dtype
    assert float((a - b).abs().max()) <= 1e-5 * scale


@pytest.mark.parametrize("backend", BACKENDS, indirect=True)
def test_linear_and_mm_are_torchs_products_for_any_strides(backend):
    g = torch.Generator().manual_seed(0)
    x, w, b = torch.randn(3, 16, 40, generator=g), torch.randn(24, 40, generator=g), torch.randn(24, generator=g)
    _close(kernels.linear(x, w, b), F.linear(x, w, b))
    _close(kernels.linear(x, w.t().contiguous().t()), F.linear(x, w))  # a transposed weight
    _close(kernels.linear(x[..., :20], w[:, :20]), F.linear(x[..., :20], w[:, :20]))  # padded rows (a column slice)
    a, m = torch.randn(40, 16, generator=g), torch.randn(24, 40, generator=g)
    _close(kernels.mm(a.t(), m.t()), a.t() @ m.t())  # both operands transposed views
    _close(kernels.mm(m[:, :8].t(), a[:24]), m[:, :8].t() @ a[:24])  # column slices
    assert kernels.linear(torch.randn(0, 40), w).shape == (0, 24)
    xt = torch.randn(40, 16, 3, generator=g).permute(2, 1, 0)  # a 3-D input that is not contiguous
    _close(kernels.linear(xt, w, b), F.linear(xt, w, b))


@pytest.mark.parametrize("backend", BACKENDS, indirect=True)
def test_a_product_autograd_must_differentiate_is_torchs_own(backend):
    w = nn.Parameter(torch.randn(5, 7))
    x = torch.randn(3, 7, requires_grad=True)
    y = kernels.linear(x, w)
    assert y.grad_fn is not None
    y.sum().backward()
    _close(x.grad, w.detach().sum(0).expand(3, 7))
    assert kernels.mm(x, w.t()).grad_fn is not None
    with torch.autocast("cpu", dtype=torch.bfloat16):  # autocast: torch's cast and product
        assert kernels.linear(x.detach(), w.detach()).dtype == torch.bfloat16
    assert kernels.linear(x.detach().double(), w.detach().double()).dtype == torch.float64


@pytest.mark.skipif("onednn" not in BACKENDS, reason="this torch has no oneDNN")
def test_packed_weights_give_the_dense_products_bit_for_bit_and_follow_in_place_changes():
    lin = nn.Linear(48, 32)
    x = torch.randn(16, 48)
    with torch.no_grad(), kernels.using("onednn"):
        dense = kernels.linear(x, lin.weight, lin.bias)
        with kernels.frozen_weights(16):
            packed = kernels.linear(x, lin.weight, lin.bias)
            assert torch.equal(packed, dense)
            assert torch.equal(kernels.linear(torch.cat([x, x, x, x]), lin.weight, lin.bias), torch.cat([dense] * 4))
            lin.weight.mul_(2)  # an in-place change inside the block is not served from the old pack
            assert torch.allclose(kernels.linear(x, lin.weight, lin.bias), F.linear(x, lin.weight, lin.bias), rtol=1e-5, atol=1e-5)


def test_resolve_names_what_computes_and_refuses_what_it_does_not_know():
    assert kernels.resolve("torch") == "torch"
    assert kernels.resolve("auto") in BACKENDS
    with pytest.raises(ValueError, match="expected auto or one of"):
        kernels.resolve("blas")
    with kernels.using("torch"):
        assert kernels.active() == "torch"
    assert kernels.active() == "torch"  # restored
    t = kernels.probe(repeats=1)
    assert set(t) == set(BACKENDS) and all(v > 0 for v in t.values())


def test_matmul_is_not_part_of_a_runs_identity():
    from akgvp.harness.identity import digest
    from akgvp.rl.config import RunConfig

    assert digest(RunConfig(train={"matmul": "onednn"})) == digest(RunConfig(train={"matmul": "torch"})) == digest(RunConfig())


@pytest.mark.skipif("onednn" not in BACKENDS, reason="this torch has no oneDNN")
@pytest.mark.parametrize("name", ["akgvp-ci", "hoz", "embclip"])
def test_under_onednn_the_recompute_gives_the_taped_loss_and_gradients_and_torchs(name):
    from test_recompute import _assert_same, _rollout_gradients, _setup

    world, builder, nav = _setup(name)
    with kernels.using("torch"):
        ref = _rollout_gradients(world, builder, nav, taped=True)
    with kernels.using("onednn"):
        _assert_same(ref, _rollout_gradients(world, builder, nav, taped=True))
        _assert_same(ref, _rollout_gradients(world, builder, nav, taped=False))


@pytest.mark.skipif("onednn" not in BACKENDS, reason="this torch has no oneDNN")
@pytest.mark.parametrize(("times", "chosen"), [({"torch": 1.0, "onednn": 0.9}, "torch"), ({"torch": 1.0, "onednn": 0.5}, "onednn")])
def test_auto_takes_onednn_only_when_it_is_clearly_faster(monkeypatch, times, chosen):
    seen = []
    monkeypatch.setattr(kernels, "probe", lambda: seen.append(torch.get_num_threads()) or times)
    kernels._auto.cache_clear()
    before = torch.get_num_threads()
    try:
        assert kernels.resolve("auto", threads=before + 1) == chosen
        assert seen == [before + 1] and torch.get_num_threads() == before  # probed at the asked count, then restored
        assert kernels.resolve("auto", threads=before + 1) == chosen and len(seen) == 1  # once per process and count
    finally:
        kernels._auto.cache_clear()  # the next resolve probes this machine again
