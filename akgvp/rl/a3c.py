"""A3C (Mnih et al. 2016) as the released code runs it, with batched workers.

- :class:`SharedAdam`: Adam (amsgrad, eps 1e-3, as released) whose moment buffers live in
  shared memory, so every worker process steps the same optimiser.
- :class:`Learner`: what one worker does. It steps ``envs_per_worker`` training episodes at once
  with :class:`~akgvp.envs.vec.VecObjectNav`; every ``rollout`` steps it sums the n-step A3C
  losses of all B rows (:func:`~akgvp.rl.returns.a3c_loss`), back-propagates through its local
  copy, clips the gradient norm, hands the gradient to the shared model and steps the shared
  Adam, then copies the shared weights back (Hogwild-style, no locks, like the released code).
  It acts without autograd and recomputes the rollout once with gradients
  (``Navigator.sequence``, batched over the T*B rows), the acting pass's random draws and
  products replayed (:mod:`akgvp.replay`): the same loss and gradients as back-propagating
  through the acting pass itself (``taped=True``, the reference), up to float rounding.
- :func:`worker_main`: the process entry of a worker (torch.multiprocessing, spawn).

Work is split in *chunks* of ``checkpoint_every`` steps. At the start of a chunk each worker
re-seeds from ``(seed, worker, chunk)`` and starts fresh episodes; at its end the model is
quiescent and the trainer validates and checkpoints. With one worker a chunk is a pure function
of (weights, optimiser state, seed, chunk index), so a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.adam import adam as fused_adam

from .. import kernels
from ..deferred import deferred_weight_grads
from ..envs.vec import VecObjectNav
from ..replay import Recording
from ..seeding import rng, seed_everything
from .config import RunConfig
from .device import autocast, model_device, resolve_device, to_device
from .returns import a3c_loss


class SharedAdam:
    """Adam (amsgrad, eps 1e-3, as released) whose state tensors are created eagerly, so they can
    be moved to shared memory and every worker process steps the same optimiser.

    The update is torch's own fused Adam (the functional ``torch.optim.adam.adam`` with
    ``fused=True``: one pass over each tensor instead of the released per-parameter loop's ~10
    elementwise ops; 4x faster on the CPU, see docs/training.md), step for step the numbers of
    ``torch.optim.Adam(..., amsgrad=True, fused=True)``, and its ``state_dict`` format, so a
    checkpoint loads into either (tested). It is not a ``torch.optim.Optimizer`` because building
    one imports ``torch._dynamo`` (``Optimizer.add_param_group`` is wrapped by
    ``torch._disable_dynamo``), about 1.2 s at the start of every process for nothing a run uses.
    """

    def __init__(self, params, lr: float = 1e-4, betas=(0.9, 0.999), eps: float = 1e-3, amsgrad: bool = True):
        self.params = list(params)
        self.param_groups = [{"lr": lr, "betas": tuple(betas), "eps": eps, "weight_decay": 0, "amsgrad": amsgrad,
                              "maximize": False, "foreach": None, "capturable": False, "differentiable": False,
                              "fused": True, "decoupled_weight_decay": False, "params": self.params}]
        self.state = {p: {"step": torch.zeros((), dtype=torch.float32, device=p.device), "exp_avg": torch.zeros_like(p.data),
                          "exp_avg_sq": torch.zeros_like(p.data), **({"max_exp_avg_sq": torch.zeros_like(p.data)} if amsgrad else {})}
                      for p in self.params}

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step of every parameter that has a gradient."""
        group = self.param_groups[0]
        params = [p for p in self.params if p.grad is not None]
        st = [self.state[p] for p in params]
        amsgrad = group["amsgrad"]
        fused_adam(
            params, [p.grad for p in params], [s["exp_avg"] for s in st], [s["exp_avg_sq"] for s in st],
            [s["max_exp_avg_sq"] for s in st] if amsgrad else [], [s["step"] for s in st], fused=True,
            amsgrad=amsgrad, beta1=group["betas"][0], beta2=group["betas"][1], lr=group["lr"],
            weight_decay=group["weight_decay"], eps=group["eps"], maximize=group["maximize"])

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.params:
            if set_to_none:
                p.grad = None
            elif p.grad is not None:
                p.grad.zero_()

    def state_dict(self) -> dict:
        """``torch.optim.Adam.state_dict()``'s format: state by parameter index, one group."""
        group = {k: v for k, v in self.param_groups[0].items() if k != "params"}
        return {"state": {i: dict(self.state[p]) for i, p in enumerate(self.params)},
                "param_groups": [{**group, "params": list(range(len(self.params)))}]}

    def load_state_dict(self, state_dict: dict) -> None:
        """Copy a state (:meth:`state_dict`'s or ``torch.optim.Adam``'s format) into this one's
        tensors, which stay where they are (shared memory included); the group's settings too."""
        groups, state = state_dict["param_groups"], state_dict["state"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError(f"optimizer state of {[len(g['params']) for g in groups]} parameter(s), this one has {len(self.params)}")
        for i, p in zip(groups[0]["params"], self.params, strict=True):
            for k, v in self.state[p].items():
                if k not in state.get(i, {}) or state[i][k].shape != v.shape:
                    raise ValueError(f"optimizer state of parameter {i}: no {k} of shape {tuple(v.shape)}")
                v.copy_(state[i][k])
        self.param_groups[0].update({k: v for k, v in groups[0].items() if k != "params"})

    def share_memory(self) -> SharedAdam:
        """Move every state tensor to shared memory."""
        for st in self.state.values():
            for v in st.values():
                v.share_memory_()
        return self


def lr_at(steps: int, tc) -> float:
    """The learning rate of an update that starts at global env step ``steps``: ``tc.lr``, or with
    ``tc.lr_final`` the linear schedule from ``lr`` (step 0) to ``lr_final`` (``total_steps``).
    A function of the step count only, so a resumed run follows the schedule it started on (the
    argument order of the pre-trainings' :func:`akgvp.pretrain.loop.lr_at`)."""
    if tc.lr_final is None:
        return tc.lr
    frac = min(max(steps / tc.total_steps, 0.0), 1.0)
    return tc.lr + (tc.lr_final - tc.lr) * frac


def clip_grad_norm(params: list[torch.nn.Parameter], max_norm: float) -> torch.Tensor:
    """``torch.nn.utils.clip_grad_norm_(params, max_norm)`` (its total norm and its scaling,
    ``clip_grads_with_norm_``), without the pass that multiplies every gradient by exactly 1.0
    when the norm is under the limit (torch keeps it to avoid a device sync; on the CPU, and with
    a learner that syncs at every step anyway, it is a pass over all gradients for nothing)."""
    total = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None], 2.0)
    if bool(max_norm / (total + 1e-6) < 1.0):  # torch's clip coefficient, before its clamp at 1
        torch.nn.utils.clip_grads_with_norm_(params, max_norm, total)
    return total


def chunk_seed(seed: int, worker: int, chunk: int) -> int:
    """The seed of one worker's chunk (independent streams via :func:`akgvp.seeding.rng`)."""
    return int(rng(seed, "a3c", worker, chunk).integers(2**31 - 1))


def pull_weights(local: torch.nn.Module, shared: torch.nn.Module) -> None:
    """Copy ``shared``'s parameters and buffers into ``local`` (same architecture) in one
    multi-tensor copy: what ``local.load_state_dict(shared.state_dict())`` does, without building
    and matching two state dicts every update (non-persistent buffers, constants, are copied too)."""
    dst = [*local.parameters(), *local.buffers()]
    src = [*shared.parameters(), *shared.buffers()]
    if len(dst) != len(src):
        raise ValueError(f"local and shared models differ: {len(dst)} vs {len(src)} tensors")
    with torch.no_grad():
        torch._foreach_copy_(dst, src)


def push_grads(local: torch.nn.Module, shared: torch.nn.Module) -> None:
    """Hand ``local``'s gradients to ``shared``: the same tensor where both live on one device
    (the released ``ensure_shared_grads``: ``shared_param._grad = param.grad``, no copy), a copy to
    the shared model's device otherwise (a GPU worker, a CPU shared model)."""
    for lp, sp in zip(local.parameters(), shared.parameters(), strict=True):
        g = lp.grad
        sp.grad = None if g is None else (g if g.device == sp.device else g.to(sp.device))


class Learner:
    """One A3C worker: a vectorized env, a local model copy, the shared model and optimiser.

    ``taped=True``: back-propagate through the acting pass itself (every step under autograd,
    the weight gradients deferred to one product per layer, :mod:`akgvp.deferred`), the way this
    learner worked before it recomputed its rollouts; the reference the tests compare against."""

    def __init__(self, cfg: RunConfig, world, builder, local: torch.nn.Module, shared: torch.nn.Module,
                 optimizer: torch.optim.Optimizer, worker: int = 0, *, taped: bool = False):
        self.cfg, self.tc = cfg, cfg.train
        self.world, self.builder = world, builder
        self.local, self.shared, self.optimizer, self.worker = local, shared, optimizer, worker
        self.device = model_device(local)  # the env and the builder stay on the CPU
        self.taped = taped

    def start_chunk(self, chunk: int) -> None:
        """Re-seed everything from ``(seed, worker, chunk)`` and start fresh episodes."""
        s = chunk_seed(self.cfg.seed, self.worker, chunk)
        seed_everything(s)
        self.env = VecObjectNav(self.world, self.tc.envs_per_worker, train_targets="seen" if self.tc.zero_shot else "all",
                                max_steps=self.tc.max_episode_steps, rewards=self.tc.rewards, seed=s)
        self.env_obs = self.env.reset()
        if hasattr(self.local, "bind_world"):
            self.local.bind_world(self.world)
        self.nav_state = None
        self.prev_probs = None  # (B, 6) the last step's action probabilities, fed back detached
        self.stats = {"episodes": 0, "successes": 0, "reward": 0.0, "length": 0, "updates": 0, "loss": 0.0}
        self._ep_reward = np.zeros(self.tc.envs_per_worker, np.float64)

    def _act(self, logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions: ``(actions (...), log pi(a) (...), entropy (...))`` for logits ``(..., 6)``."""
        logp = F.log_softmax(logits.float(), -1)
        p = logp.exp()
        a = torch.multinomial(p.detach().reshape(-1, p.shape[-1]), 1).view(p.shape[:-1])
        return a, logp.gather(-1, a.unsqueeze(-1)).squeeze(-1), -(p * logp).sum(-1)

    @staticmethod
    def _log_probs(logits: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log pi(a), entropy)`` of the taken ``actions`` under ``logits (..., 6)`` (what :meth:`_act`
        returns beside the actions)."""
        logp = F.log_softmax(logits.float(), -1)
        return logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1), -(logp.exp() * logp).sum(-1)

    def _record(self, r: np.ndarray, done: np.ndarray, info: dict) -> None:
        self._ep_reward += r
        for i in np.flatnonzero(done):
            self.stats["episodes"] += 1
            self.stats["successes"] += int(info["success"][i])
            self.stats["length"] += int(info["length"][i])
            self.stats["reward"] += float(self._ep_reward[i])
            self._ep_reward[i] = 0.0

    def _rollout_step(self, lps: list, ents: list, vals: list, rews: list, dones: list) -> None:
        """One step of all B episodes: act, step the env, append the loss terms of the step."""
        out = self.local(to_device(self.builder(self.env_obs, self.prev_probs), self.device), self.nav_state)
        a, lp, ent = self._act(out.logits)
        self.prev_probs = torch.softmax(out.logits.detach().float(), 1)
        self._env_step(a, rews, dones)
        lps.append(lp), ents.append(ent), vals.append(out.value.float())
        self.nav_state = out.state

    def rollout(self) -> dict[str, torch.Tensor]:
        """``rollout`` steps of all B episodes; returns the A3C loss terms (with gradients)."""
        if self.taped:
            return self._rollout_taped()
        tc, dev, rec = self.tc, self.device, Recording()
        steps, actions, rews, dones, state = [], [], [], [], self.nav_state
        with autocast(dev, tc.bf16):  # one block: autocast casts each weight once per rollout
            with torch.no_grad():
                with rec.acting(self.local), kernels.frozen_weights(self.tc.envs_per_worker):
                    for _ in range(tc.rollout):
                        steps.append(to_device(self.builder(self.env_obs, self.prev_probs), dev))
                        out = self.local(steps[-1], self.nav_state)
                        actions.append(self._act(out.logits)[0])
                        self.prev_probs = torch.softmax(out.logits.detach().float(), 1)
                        self._env_step(actions[-1], rews, dones)
                        self.nav_state = out.state
                bootstrap = self.local(to_device(self.builder(self.env_obs, self.prev_probs), dev), self.nav_state).value.float()
            with rec.replaying(self.local):
                logits, values = self.local.sequence(steps, state)
        lp, ent = self._log_probs(logits, torch.stack(actions))
        return a3c_loss(lp, ent, values.float(), torch.stack(rews).to(dev), torch.stack(dones).to(dev),
                        bootstrap, gamma=tc.gamma, tau=tc.gae_tau, value_coef=tc.value_coef, entropy_coef=tc.entropy_coef)

    def _env_step(self, actions: torch.Tensor, rews: list, dones: list) -> None:
        self.env_obs, r, done, info = self.env.step(actions.cpu().numpy())
        rews.append(torch.from_numpy(r)), dones.append(torch.from_numpy(done))
        self._record(r, done, info)

    def _rollout_taped(self) -> dict[str, torch.Tensor]:
        """:meth:`rollout` with the acting pass under autograd (``taped=True``)."""
        lps, ents, vals, rews, dones = [], [], [], [], []
        with autocast(self.device, self.tc.bf16):  # one block: autocast casts each weight once per rollout
            for _ in range(self.tc.rollout):
                self._rollout_step(lps, ents, vals, rews, dones)
            with torch.no_grad():
                bootstrap = self.local(to_device(self.builder(self.env_obs, self.prev_probs), self.device), self.nav_state).value.float()
        self.nav_state = {k: v.detach() for k, v in self.nav_state.items()}
        tc, dev = self.tc, self.device
        return a3c_loss(torch.stack(lps), torch.stack(ents), torch.stack(vals), torch.stack(rews).to(dev), torch.stack(dones).to(dev),
                        bootstrap, gamma=tc.gamma, tau=tc.gae_tau, value_coef=tc.value_coef, entropy_coef=tc.entropy_coef)

    def gradients(self) -> dict[str, torch.Tensor]:
        """One rollout; leaves its loss's gradient in the local model's ``.grad`` and returns the
        loss terms."""
        self.local.zero_grad(set_to_none=True)
        with deferred_weight_grads(self.local) if self.taped else contextlib.nullcontext():  # taped: one weight-gradient matmul per layer
            loss = self.rollout()
            loss["total"].backward()
        return loss

    def update(self) -> int:
        """One rollout + one shared-Adam step. Returns the env steps taken."""
        if self.local is not self.shared:
            pull_weights(self.local, self.shared)
        loss = self.gradients()
        clip_grad_norm(list(self.local.parameters()), self.tc.grad_clip)
        if self.local is not self.shared:
            push_grads(self.local, self.shared)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.stats["updates"] += 1
        self.stats["loss"] += float(loss["total"].detach())
        return self.tc.rollout * self.tc.envs_per_worker

    def run_chunk(self, chunk: int, start_steps: int, target_steps: int, counter=None) -> dict:
        """Update until the step counter reaches ``target_steps``; returns this chunk's stats.

        ``counter``: a shared ``mp.Value`` (several workers) or None (one worker, local count).
        """
        self.start_chunk(chunk)
        t0, steps = time.perf_counter(), start_steps
        while steps < target_steps:
            self.optimizer.param_groups[0]["lr"] = lr_at(steps, self.tc)
            n = self.update()
            if counter is None:
                steps += n
            else:
                with counter.get_lock():
                    counter.value += n
                    steps = counter.value
        return {**self.stats, "seconds": time.perf_counter() - t0, "steps": steps}


def worker_main(worker: int, cfg_json: str, shared, optimizer, counter, commands, results) -> None:
    """Process entry of a worker: build the world and a local model, then serve chunk commands
    ``(chunk, start_steps, target_steps)`` from ``commands`` until ``None``; put stats on ``results``."""
    from .context import open_training

    cfg = RunConfig.model_validate_json(cfg_json)
    torch.set_num_threads(cfg.train.threads)
    kernels.set_backend(kernels.resolve(cfg.train.matmul))
    ctx = open_training(cfg)
    local = ctx.make_navigator().to(resolve_device(cfg.train.device))
    local.load_state_dict(shared.state_dict())
    local.train()
    learner = Learner(cfg, ctx.world, ctx.builder, local, shared, optimizer, worker)
    while (cmd := commands.get()) is not None:
        chunk, start, target = cmd
        try:
            results.put(("ok", worker, learner.run_chunk(chunk, start, target, counter)))
        except Exception as e:  # report, do not hang the trainer
            results.put(("error", worker, f"{type(e).__name__}: {e}"))
