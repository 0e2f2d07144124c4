"""n-step returns, GAE and the A3C loss against hand-computed values."""

from __future__ import annotations

import math

import torch

from akgvp.rl.returns import a3c_loss, discounted_returns, gae

T = torch.tensor


def test_returns_bootstrap_and_cut_at_done():
    r = T([[1.0, 0.0], [2.0, 1.0], [3.0, 0.0]])
    d = T([[False, False], [True, False], [False, False]])
    boot = T([10.0, 4.0])
    out = discounted_returns(r, d, boot, 0.5)
    # column 0: R2 = 3 + .5*10 = 8; R1 = 2 (done); R0 = 1 + .5*2 = 2
    # column 1: R2 = 0 + .5*4 = 2; R1 = 1 + .5*2 = 2; R0 = 0 + .5*2 = 1
    torch.testing.assert_close(out, T([[2.0, 1.0], [2.0, 2.0], [8.0, 2.0]]))


def test_gae_hand_computed():
    r, v = T([[1.0], [0.0]]), T([[0.5], [2.0]])
    d, boot = T([[False], [False]]), T([3.0])
    g, lam = 0.9, 0.5
    delta1 = 0.0 + g * 3.0 - 2.0          # 0.7
    delta0 = 1.0 + g * 2.0 - 0.5          # 2.3
    a1 = delta1
    a0 = delta0 + g * lam * a1            # 2.3 + 0.315
    torch.testing.assert_close(gae(r, v, d, boot, g, lam), T([[a0], [a1]]))


def test_gae_with_tau_one_is_return_minus_value():
    g = torch.Generator().manual_seed(0)
    r, v = torch.randn(6, 3, generator=g), torch.randn(6, 3, generator=g)
    d = torch.rand(6, 3, generator=g) < 0.3
    boot = torch.randn(3, generator=g)
    torch.testing.assert_close(gae(r, v, d, boot, 0.99, 1.0), discounted_returns(r, d, boot, 0.99) - v)


def test_gae_does_not_bootstrap_across_done():
    r, v = T([[0.0], [0.0]]), T([[0.0], [100.0]])
    d = T([[True], [False]])
    out = gae(r, v, d, T([0.0]), 0.99, 1.0)
    assert out[0, 0] == 0.0  # the next row's value (a new episode) is not used


def test_a3c_loss_hand_computed():
    lp = T([[-1.0], [-2.0]], requires_grad=True)
    ent = T([[0.5], [0.25]])
    v = T([[1.0], [0.0]], requires_grad=True)
    r, d, boot = T([[1.0], [5.0]]), T([[False], [True]]), T([7.0])
    gamma = 0.9
    out = a3c_loss(lp, ent, v, r, d, boot, gamma=gamma, tau=1.0, value_coef=0.5, entropy_coef=0.01)
    R1, R0 = 5.0, 1.0 + gamma * 5.0       # the bootstrap is cut by done
    value = 0.5 * (R0 - 1.0) ** 2 + 0.5 * (R1 - 0.0) ** 2
    adv0, adv1 = R0 - 1.0, R1 - 0.0
    policy = -(-1.0 * adv0 + -2.0 * adv1) - 0.01 * 0.75
    assert math.isclose(out["value"].item(), value, rel_tol=1e-6)
    assert math.isclose(out["policy"].item(), policy, rel_tol=1e-6)
    assert math.isclose(out["total"].item(), policy + 0.5 * value, rel_tol=1e-6)
    out["total"].backward()
    torch.testing.assert_close(lp.grad, T([[-adv0], [-adv1]]))     # advantages are constants
    torch.testing.assert_close(v.grad, 0.5 * T([[-(R0 - 1.0)], [-(R1 - 0.0)]]))


def test_a3c_loss_sums_rows_like_separate_episodes():
    g = torch.Generator().manual_seed(1)
    args = [torch.randn(5, 4, generator=g) for _ in range(4)]
    d, boot = torch.rand(5, 4, generator=g) < 0.2, torch.randn(4, generator=g)
    whole = a3c_loss(*args, d, boot)["total"]
    parts = sum(a3c_loss(*[a[:, i:i + 1] for a in args], d[:, i:i + 1], boot[i:i + 1])["total"] for i in range(4))
    torch.testing.assert_close(whole, parts)


def test_valid_mask_removes_rows():
    lp, ent, v, r = (torch.ones(3, 2) for _ in range(4))
    d, boot = torch.zeros(3, 2, dtype=torch.bool), torch.ones(2)
    valid = T([[1.0, 0.0]] * 3)
    torch.testing.assert_close(a3c_loss(lp, ent, v, r, d, boot, valid=valid)["total"],
                               a3c_loss(lp[:, :1], ent[:, :1], v[:, :1], r[:, :1], d[:, :1], boot[:1])["total"])
