"""n-step returns, GAE and the A3C loss as pure functions (Mnih et al. 2016; Schulman et al. 2016).

All arrays are time-major ``(T, B)``: T rollout steps of B episodes. ``dones[t]`` is True when
the episode in that row ended with the action of step t (the next row is a fresh episode, so
nothing is bootstrapped across it). ``bootstrap (B,)`` is the critic's value of the observation
after the last step (ignored where ``dones[T-1]``).

The released code (SAVN/HOZ/L-sTDE/AKGVP ``a3c_train.py``) computes, per episode::

    R = gamma R + r_t;  value_loss += 0.5 (R - V_t)^2
    delta_t = r_t + gamma V_{t+1} - V_t;  gae = gamma tau gae + delta_t
    policy_loss -= log pi(a_t) gae + beta H_t
    loss = policy_loss + value_coef value_loss

:func:`a3c_loss` is exactly that, summed over the B rows (see docs/training.md).
"""

from __future__ import annotations

import torch
from torch import Tensor


def discounted_returns(rewards: Tensor, dones: Tensor, bootstrap: Tensor, gamma: float) -> Tensor:
    """n-step returns ``R_t = r_t + gamma (1 - d_t) R_{t+1}``, ``R_T = bootstrap``; ``(T, B)``."""
    not_done = 1.0 - dones.float()
    out = torch.empty_like(rewards)
    r = bootstrap
    for t in range(rewards.shape[0] - 1, -1, -1):
        r = rewards[t] + gamma * not_done[t] * r
        out[t] = r
    return out


def gae(rewards: Tensor, values: Tensor, dones: Tensor, bootstrap: Tensor, gamma: float, tau: float) -> Tensor:
    """Generalised advantages ``A_t = delta_t + gamma tau (1 - d_t) A_{t+1}`` with
    ``delta_t = r_t + gamma (1 - d_t) V_{t+1} - V_t`` (``V_T = bootstrap``); ``(T, B)``."""
    not_done = 1.0 - dones.float()
    nxt = torch.cat([values[1:], bootstrap.unsqueeze(0)], 0)
    delta = rewards + gamma * not_done * nxt - values
    out = torch.empty_like(rewards)
    a = torch.zeros_like(bootstrap)
    for t in range(rewards.shape[0] - 1, -1, -1):
        a = delta[t] + gamma * tau * not_done[t] * a
        out[t] = a
    return out


def a3c_loss(log_probs: Tensor, entropies: Tensor, values: Tensor, rewards: Tensor, dones: Tensor,
             bootstrap: Tensor, *, gamma: float = 0.99, tau: float = 1.0, value_coef: float = 0.5,
             entropy_coef: float = 0.01, valid: Tensor | None = None) -> dict[str, Tensor]:
    """The released A3C loss summed over steps and rows; every input ``(T, B)`` except
    ``bootstrap (B,)``. ``log_probs`` and ``values`` carry gradients; returns and advantages are
    computed from detached values. Returns ``total``, ``policy``, ``value``, ``entropy`` (scalars)."""
    valid = torch.ones_like(rewards) if valid is None else valid.float()
    v = values.detach()
    ret = discounted_returns(rewards, dones, bootstrap.detach(), gamma)
    adv = gae(rewards, v, dones, bootstrap.detach(), gamma, tau)
    value_loss = (0.5 * (ret - values).pow(2) * valid).sum()
    entropy = (entropies * valid).sum()
    policy_loss = -(log_probs * adv * valid).sum() - entropy_coef * entropy
    return {"total": policy_loss + value_coef * value_loss, "policy": policy_loss, "value": value_loss, "entropy": entropy}
