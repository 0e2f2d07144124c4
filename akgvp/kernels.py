"""The navigators' fp32 matrix products on the CPU, by whichever of torch's two libraries computes
them faster on this machine.

torch multiplies fp32 matrices on the CPU with its BLAS (MKL in the x86 wheels), and ships oneDNN
beside it (``torch.ops.mkldnn._linear_pointwise``, the kernel torch's own compiler emits for
linear layers). Which is faster depends on the CPU, not on the code: on an AMD EPYC of family 26
(AVX-512), one thread, oneDNN multiplies about twice as fast as MKL, which does not use the wide
units there (``benchmarks/train_speed.py`` prints both libraries' rates in its header); on the
AVX2 EPYC of earlier measurements it did no better than MKL. So the choice is made at
start-up by timing the two on the learner's shapes (:func:`resolve` with ``auto``), never by the
CPU's name, and a run's tags say which one computed it (``env.matmul``).

Both are fp32 products of the same operands: they differ only in the order of the sums (relative
~1e-7 per product), like the kernels of two CPUs. On one machine each is deterministic.

Only the learner's products go through here: the custom backward passes (the recompute's
:mod:`akgvp.replay`, the LSTM's BPTT, the 1x1 convs as matmuls) and forward passes without
autograd (acting, validation, evaluation). A product that autograd must differentiate, a tensor off
the CPU, a non-fp32 tensor or an open autocast block always takes torch's own ``F.linear``, so this
module can never change a gradient, a device or a dtype.

:func:`torch_threads` (the intra-op thread count of a block) lives here too: the other half of
how a process computes on the CPU, and what the library probe runs under.
"""

from __future__ import annotations

import contextlib
import functools
import time

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: ``torch``: torch's own products (MKL / its BLAS); ``onednn``: ``torch.ops.mkldnn._linear_pointwise``.
BACKENDS = ("torch", "onednn")
#: ``auto`` takes oneDNN only when it is at least this much faster on the probe, so that a near
#: tie stays with torch's default and a second run on the same machine makes the same choice.
MARGIN = 1.25
#: The probe's products ``(rows, in, out)``: one rollout step of 16 envs through an LSTM cell of
#: the demo (1024 + 512 -> 4 x 512) and the same over a 10-step rollout.
PROBE_SHAPES = ((16, 1536, 2048), (160, 1536, 2048))

_state = {"backend": "torch", "packed": None}


def available() -> tuple[str, ...]:
    """The backends this torch build has (oneDNN only where ``torch.backends.mkldnn`` is built)."""
    return BACKENDS if torch.backends.mkldnn.is_available() else BACKENDS[:1]


def active() -> str:
    """The backend products take now."""
    return _state["backend"]


def set_backend(name: str) -> None:
    """Make ``name`` (one of :func:`available`) the backend of this process."""
    if name not in available():
        raise ValueError(f"matmul backend {name!r}: expected one of {available()}")
    _state["backend"] = name


@contextlib.contextmanager
def torch_threads(n: int):
    """Run a block with ``n`` torch intra-op threads, then restore the previous count."""
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


@contextlib.contextmanager
def using(spec: str):
    """Run a block with the backend ``spec`` resolves to (:func:`resolve`), then restore."""
    old = _state["backend"]
    set_backend(resolve(spec))
    try:
        yield _state["backend"]
    finally:
        _state["backend"] = old


def resolve(spec: str, threads: int | None = None) -> str:
    """``torch`` | ``onednn`` as asked, or for ``auto`` the faster on this machine at ``threads``
    torch threads (default: the current count) by :func:`probe`, once per process and count."""
    if spec != "auto":
        if spec not in BACKENDS:
            raise ValueError(f"matmul backend {spec!r}: expected auto or one of {BACKENDS}")
        return spec if spec in available() else "torch"
    if "onednn" not in available():
        return "torch"
    return _auto(threads or torch.get_num_threads())


@functools.cache
def _auto(threads: int) -> str:
    with torch_threads(threads):
        t = probe()
    return "onednn" if t["torch"] >= MARGIN * t["onednn"] else "torch"


def probe(repeats: int = 8) -> dict[str, float]:
    """Seconds per pass over :data:`PROBE_SHAPES` of each available backend (best of
    ``repeats``), weights dense as the backward's are; ~0.1-0.3 s in all."""
    g = torch.Generator().manual_seed(0)
    ops = [(torch.randn(m, k, generator=g), torch.randn(n, k, generator=g)) for m, k, n in PROBE_SHAPES]
    out = {}
    for name in available():
        fn = _onednn if name == "onednn" else F.linear
        best = float("inf")
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            for x, w in ops:
                fn(x, w, None)
            best = min(best, time.perf_counter() - t0)
        out[name] = best
    return out


def _onednn(x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
    return torch.ops.mkldnn._linear_pointwise(_plain(x), _plain(weight), bias, "none", [], "")


def _plain(t: Tensor) -> Tensor:
    """``t``, or a contiguous copy where it is neither contiguous nor the transpose of a
    contiguous tensor: oneDNN multiplies an operand with padded rows (a column slice of a weight)
    by a generic kernel, orders of magnitude slower (a 16-row product with the LSTM's ``W_hh``
    slice took hundreds of ms, its contiguous copy well under one)."""
    if t.layout != torch.strided or t.dim() != 2 or t.is_contiguous() or t.t().is_contiguous():
        return t
    return t.t().contiguous().t() if t.stride(0) == 1 else t.contiguous()  # copy along the rows it has


def _eligible(*ts: Tensor | None) -> bool:
    if torch.is_autocast_enabled("cpu"):
        return False
    grad = torch.is_grad_enabled()
    return all(t is None or (t.device.type == "cpu" and t.dtype == torch.float32 and not (grad and t.requires_grad)) for t in ts)


def linear(x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
    """``F.linear(x, weight, bias)``: ``x (..., in)``, ``weight (out, in)`` (any strides),
    ``bias (out,)`` -> ``(..., out)``, by the active backend where it may (module docstring)."""
    if _state["backend"] != "onednn" or not _eligible(x, weight, bias):
        return F.linear(x, weight, bias)
    packed = _state["packed"]
    if packed is not None and isinstance(weight, nn.Parameter):
        weight = packed.get(weight)
    if x.dim() == 2:
        return _onednn(x, weight, bias)
    return _onednn(x.reshape(-1, x.shape[-1]), weight, bias).view(*x.shape[:-1], -1)  # rows first, as 2-D


def mm(a: Tensor, b: Tensor) -> Tensor:
    """``a @ b`` for ``a (m, k)``, ``b (k, n)`` (any strides), by the active backend where it may."""
    if _state["backend"] != "onednn" or not _eligible(a, b):
        return a @ b
    return _onednn(a, b.t(), None)


class _Packs:
    """oneDNN's blocked copies of a model's weights, made on first use and valid while the
    weights do not change (checked by the tensor's version counter)."""

    def __init__(self, rows: int):
        self.rows, self.items = rows, {}

    def get(self, w: nn.Parameter) -> Tensor:
        hit = self.items.get(id(w))
        if hit is not None and hit[0] is w and hit[1] == w._version:
            return hit[2]
        if not w.is_contiguous() or w.dim() != 2:
            return w
        packed = torch.ops.mkldnn._reorder_linear_weight(w.detach(), self.rows)
        self.items[id(w)] = (w, w._version, packed)
        return packed


@contextlib.contextmanager
def frozen_weights(rows: int):
    """A block in which the parameters passed to :func:`linear` do not change (a rollout's acting
    pass, an evaluation): under oneDNN each weight is packed once, on first use, for products of
    about ``rows`` rows (the same values as the dense weight, bit for bit; faster at few rows).
    A weight changed in place inside the block is packed again (its version counter moved)."""
    old = _state["packed"]
    _state["packed"] = _Packs(rows) if _state["backend"] == "onednn" else None
    try:
        yield
    finally:
        _state["packed"] = old
