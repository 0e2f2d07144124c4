"""Evaluation on a fixed episode list (paper IV-A): SR, SPL, DTS overall and for L* >= 5
(counted as the released code: moves >= 4, :mod:`akgvp.envs.metrics`).

Episodes are stepped in batches with :class:`~akgvp.envs.vec.VecObjectNav` (each listed episode
runs exactly once), at most ``max_steps`` actions (``max_steps_living_room`` in living rooms).

Each evaluation has one or more *readings* of the policy (``EvalConfig.readings``), each a full
pass over the list: ``sampled`` draws the action from the policy's distribution, ``argmax``
takes its most likely action, as the released code validates and tests
(``agents/agent.py`` ``action(training=False)``, called so by ``runners/a3c_val.py``). Both
are reported: argmax is the released reading, and sampled is the one a random walker (the
yardstick) must use and the one under which a policy that has not learnt to break its loops
still reaches targets. The first reading is the primary one (metrics ``SR``, ...,
``episodes.csv``); the others carry a suffix (``SR_argmax``, ``episodes-argmax.csv``).
Sampling uses the Gumbel-max trick with noise drawn from
``rng(seed, "eval", scene, target, start, index)`` per episode, so an episode's actions do not depend on the batch size or on which slot it ran in:
the same checkpoint and seed give identical numbers.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from .. import kernels
from ..constants import ROOM_TYPES
from ..envs.metrics import behaviour, proximity_summary, summarize
from ..envs.trace import EpisodeTrace
from ..envs.vec import VecObjectNav, step_states
from ..io import atomic_write_bytes, atomic_write_json
from ..kernels import torch_threads
from ..seeding import rng
from .checkpoint import load_checkpoint, load_model_state
from .config import EvalConfig, RunConfig
from .device import autocast, model_device, resolve_device, to_device
from .layout import eval_threads
from .tde import summarize_tde, write_tde

if TYPE_CHECKING:
    from ..encoders.store import FeatureStore
    from ..scenes.world import World

CSV_COLUMNS = ("episode", "scene", "target", "start", "actions", "success", "L", "L*", "shortest_moves", "final_distance")


@dataclass
class EvalResult:
    """Metrics (SR, SPL, DTS, SR_L5, SPL_L5, episodes), the per-episode CSV and recorded traces."""

    metrics: dict[str, float]
    csv: Path | None
    traces: list[EpisodeTrace] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)
    #: Further files of the evaluation to log (the TDE-scale histogram of CI navigators).
    artifacts: list[Path] = field(default_factory=list)
    #: Per-step TDE scale of every active row, ``(n,)`` (empty for navigators without TDE).
    tde_scale: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    #: How many torch threads the evaluation used, and why (:func:`akgvp.rl.layout.eval_threads`).
    threads: str = ""
    #: The world (the list's scenes) and the feature store the evaluation stepped, so a recording
    #: of its traces draws on them instead of opening them again (:func:`akgvp.viz.runs.record_traces`).
    world: World | None = None
    store: FeatureStore | None = None


class _Slot:
    """What one env slot accumulates for its current episode."""

    def __init__(self, episode: int, start_state: int, noise: np.ndarray | None, record: bool, index: int | None = None):
        self.episode, self.noise, self.record = episode, noise, record
        self.index = episode if index is None else index  # the episode's index in the fixed list
        self.states, self.actions = [start_state], []
        self.probs, self.values, self.rewards, self.zones = [], [], [], []


def _limits(ec: EvalConfig) -> dict[str, int]:
    return {rt: (ec.max_steps_living_room if rt == "living_room" else ec.max_steps) for rt in ROOM_TYPES}


def _choose(logits: torch.Tensor, slots: list[_Slot | None], t: np.ndarray, greedy: bool) -> np.ndarray:
    """Greedy argmax, or Gumbel-max sampling with each slot's own per-episode noise."""
    lg = logits.float().cpu().numpy()
    if greedy:
        return lg.argmax(1)
    g = np.stack([s.noise[min(int(ti), len(s.noise) - 1)] if s is not None else np.zeros(lg.shape[1]) for s, ti in zip(slots, t, strict=True)])
    return (lg + g).argmax(1)


def _zone(info: dict | None, key: str, i: int) -> int:
    if not info or key not in info:
        return -1
    return int(info[key][i])


def run_episodes(model: torch.nn.Module, world, builder, episodes: list, ec: EvalConfig, *, seed: int = 0,
                 record: list[int] | None = None, bf16: bool = False, navigator: str = "",
                 tde: list[np.ndarray] | None = None, ids: list[int] | None = None,
                 greedy: bool = False) -> tuple[list[dict], list[EpisodeTrace]]:
    """Run every episode once, actions sampled (``greedy``: argmax); returns per-episode rows (in
    list order) and traces of ``record``.
    With ``tde`` (a list), the navigator's per-step ``info["tde_scale"]`` of the active rows is
    appended to it. ``ids``: each episode's index in the fixed list when ``episodes`` is a part of
    it (default 0..n-1); the noise, ``record`` and the rows' ``episode`` use it, so a part replays
    those episodes of the full list."""
    was_training = model.training
    model.eval()
    if hasattr(model, "bind_world"):
        model.bind_world(world)
    torch.manual_seed(seed)
    record_set = set(record or [])
    env = VecObjectNav(world, min(ec.batch, len(episodes)), episodes=episodes, max_steps=_limits(ec), seed=seed)
    obs, state = env.reset(), None
    prev_probs = torch.zeros(env.n, 6)  # each slot's last action probabilities, fed back (Obs.prev_probs)
    slots: list[_Slot | None] = [None] * env.n
    rows: list[dict] = []
    traces: list[EpisodeTrace] = []
    horizon = max(ec.max_steps, ec.max_steps_living_room)

    def open_slot(i: int) -> None:
        e = int(env.episode_id[i])
        ep, index = episodes[e], (ids[e] if ids is not None else e)
        noise = None if greedy else rng(seed, "eval", ep.scene, ep.target, ep.start, index).gumbel(size=(horizon, 6))
        slots[i] = _Slot(e, world.local(int(obs.state[i]))[1], noise, index in record_set, index)

    for i in np.flatnonzero(obs.active):
        open_slot(int(i))
    with torch.no_grad(), autocast(model_device(model), bf16), kernels.frozen_weights(ec.batch):  # one block: weights cast / packed once
        while not env.finished:
            act = np.flatnonzero(obs.active)  # finished slots are left out of the forward pass
            out, state = _forward(model, builder, obs, state, act, prev_probs)
            if tde is not None and out.info and "tde_scale" in out.info:
                tde.append(out.info["tde_scale"].float().reshape(-1).cpu().numpy().copy())
            actions = np.zeros(env.n, dtype=np.int64)
            actions[act] = _choose(out.logits, [slots[i] for i in act], obs.t[act], greedy)
            probs_t = torch.softmax(out.logits.float(), 1).cpu()
            prev_probs[torch.from_numpy(act)] = probs_t
            probs = probs_t.numpy()
            post = step_states(world, obs.state, actions, obs.target)[0] - world.offsets[obs.scene]
            nxt, reward, done, info = env.step(actions)
            for j, i in enumerate(act):
                _advance(slots[i], int(actions[i]), int(post[i]), probs[j], out, float(reward[i]), j)
            for i in np.flatnonzero(done):
                rows.append(_row(slots[i], episodes[slots[i].episode], info, i))
                if slots[i].record:
                    traces.append(_trace(slots[i], episodes[slots[i].episode], bool(info["success"][i]), navigator))
                slots[i] = None
            obs = nxt
            for i in np.flatnonzero(obs.episode_start & obs.active):
                open_slot(int(i))
    model.train(was_training)
    rows.sort(key=lambda r: r["episode"])
    traces.sort(key=lambda tr: tr.extra["episode"])
    return rows, traces


def _forward(model, builder, obs, state, act: np.ndarray, prev_probs: torch.Tensor):
    """The navigator on the rows ``act`` only; returns its output and the full-batch state.
    ``prev_probs (n, 6)``: every slot's last action probabilities."""
    dev = model_device(model)
    if len(act) == len(obs.active):  # every slot active: no gather / scatter of the state
        out = model(to_device(builder(obs, prev_probs), dev), state)
        return out, dict(out.state)
    sub = dataclasses.replace(obs, **{f.name: getattr(obs, f.name)[act] for f in dataclasses.fields(obs)})
    rows = torch.from_numpy(act).to(dev)
    sub_state = None if state is None else {k: v[rows] for k, v in state.items()}
    out = model(to_device(builder(sub, prev_probs[torch.from_numpy(act)]), dev), sub_state)
    if state is None:
        return out, dict(out.state)
    for k, v in out.state.items():
        state[k][rows] = v.to(state[k].dtype)
    return out, state


def _advance(slot: _Slot, action: int, local_state: int, probs: np.ndarray, out, reward: float, i: int) -> None:
    slot.actions.append(action)
    slot.states.append(local_state)
    if slot.record:
        slot.probs.append(probs)
        slot.values.append(float(out.value[i]))
        slot.rewards.append(float(reward))
        slot.zones.append((_zone(out.info, "current_zone", i), _zone(out.info, "subgoal_zone", i), _zone(out.info, "target_zone", i)))


def _row(slot: _Slot, ep, info: dict, i: int) -> dict:
    return {
        "episode": slot.index, "scene": ep.scene, "target": ep.target, "start": ep.start,
        "actions": " ".join(map(str, slot.actions)), "success": bool(info["success"][i]),
        "L": int(info["length"][i]), "L*": int(info["shortest"][i]) + 1, "shortest_moves": int(info["shortest"][i]),
        "final_distance": float(info["final_distance"][i]),
    }


def _trace(slot: _Slot, ep, success: bool, navigator: str) -> EpisodeTrace:
    zones = np.array(slot.zones, dtype=np.int64).reshape(-1, 3)
    has_zones = bool((zones >= 0).any())
    return EpisodeTrace(
        scene=ep.scene, target=ep.target, states=slot.states, actions=slot.actions,
        probs=np.array(slot.probs, dtype=np.float32).reshape(-1, 6), values=np.array(slot.values, dtype=np.float32),
        rewards=np.array(slot.rewards, dtype=np.float32), success=success, navigator=navigator,
        current_zone=zones[:, 0] if has_zones else None, subgoal_zone=zones[:, 1] if has_zones else None,
        target_zone=int(zones[0, 2]) if has_zones else None, extra={"episode": slot.index},
    )


def metrics_of(rows: list[dict], proximity: bool = False) -> dict[str, float]:
    """SR, SPL, DTS, SR_L5, SPL_L5 of per-episode rows (:func:`akgvp.envs.metrics.summarize`) and
    how they ended (:func:`akgvp.envs.metrics.behaviour`);
    with ``proximity`` also the second success reading (``SR_prox`` ..., :func:`proximity_summary`)."""
    col = {k: np.array([r[k] for r in rows]) for k in ("success", "shortest_moves", "L", "final_distance")}
    out = summarize(col["success"], col["shortest_moves"], col["L"], col["final_distance"])
    out.update(behaviour(col["success"], col["shortest_moves"], [np.array(r["actions"].split(), dtype=np.int64) for r in rows]))
    if proximity:
        out.update(proximity_summary(col["shortest_moves"], col["L"], col["final_distance"]))
    return out


def write_csv(path: Path, rows: list[dict]) -> Path:
    """The per-episode CSV, written atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**r, "final_distance": f"{r['final_distance']:.4f}", "success": int(r["success"])})
    atomic_write_bytes(path, buf.getvalue().encode())
    return path


def _check_indices(cfg: RunConfig, n: int, indices: list[int] | None, field: str) -> None:
    """Every index of ``indices`` is one of the ``n`` episodes of the run's list (checked before
    anything runs or is written)."""
    bad = sorted(i for i in indices or [] if not 0 <= i < n)
    if bad:
        from ..envs.episodes import SPLIT_FILES
        from ..errors import InputError
        from .context import run_paths

        raise InputError(run_paths(cfg).episodes / SPLIT_FILES[cfg.eval.episodes], field,
                         f"episode indices in [0, {n}) of this list", bad)


def evaluate(checkpoint: Path, cfg: RunConfig, out_dir: Path, record: list[int] | None = None,
             threads: int | None = None, only: list[int] | None = None) -> EvalResult:
    """Evaluate ``checkpoint`` on ``cfg.eval.episodes`` in each of ``cfg.eval.readings`` (module
    docstring); writes ``episodes.csv`` (primary reading), ``episodes-<reading>.csv`` (the others)
    and ``metrics.json`` under ``out_dir``. Deterministic: same checkpoint + ``cfg.seed`` =>
    identical numbers, whatever the torch thread count (``threads``; default: every CPU that other
    work leaves free, :func:`akgvp.rl.layout.eval_threads`). ``only``: just these indices of the
    list, each with its own noise, primary reading only (the metrics are then of those episodes
    alone; ``akgvp.viz``'s replays)."""
    from .context import open_episodes, open_navigator

    ckpt = load_checkpoint(checkpoint)
    episodes, world, builder = open_episodes(cfg, cfg.eval.episodes)
    _check_indices(cfg, len(episodes), record, "--record")
    _check_indices(cfg, len(episodes), only, "episodes")
    model = open_navigator(cfg, builder.dims)
    load_model_state(model, ckpt, checkpoint, cfg.navigator.name)
    model.to(resolve_device(cfg.train.device))
    ids = None
    if only is not None:
        ids = sorted(set(only))
        episodes = [episodes[i] for i in ids]
    readings = active_readings(cfg.eval.readings[:1] if only is not None else cfg.eval.readings, model)
    threads, why = (threads, f"{threads} torch thread(s), as asked") if threads else eval_threads(os.cpu_count() or 1)
    out_dir = Path(out_dir)
    metrics: dict[str, float] = {}
    tde: list[np.ndarray] = []
    for k, reading in enumerate(readings):
        with torch_threads(threads), kernels.using(cfg.train.matmul):
            rows_k, traces_k = run_episodes(model, world, builder, episodes, cfg.eval, seed=cfg.seed,
                                            record=record if k == 0 else None, bf16=cfg.eval.bf16,
                                            navigator=cfg.navigator.name, tde=tde if k == 0 else None, ids=ids,
                                            greedy=reading == "argmax")
        suffix = "" if k == 0 else f"_{reading}"
        metrics.update({f"{m}{suffix}": v for m, v in metrics_of(rows_k, cfg.eval.proximity_success).items()})
        path_k = write_csv(out_dir / ("episodes.csv" if k == 0 else f"episodes-{reading}.csv"), rows_k)
        if k == 0:
            rows, traces, path = rows_k, traces_k, path_k
    scale = np.concatenate(tde) if tde else np.zeros(0, np.float32)
    artifacts: list[Path] = [out_dir / f"episodes-{r}.csv" for r in readings[1:]]
    if len(scale):
        metrics.update(summarize_tde(scale))
        artifacts += write_tde(out_dir, scale, f"{cfg.navigator.name} on {cfg.eval.episodes}: per-step TDE scale")
    finite = {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}  # standard JSON: no NaN / Infinity
    atomic_write_json(out_dir / "metrics.json", {"metrics": finite, "checkpoint": str(checkpoint),
                                                 "episodes": cfg.eval.episodes, "seed": cfg.seed,
                                                 "readings": list(readings),
                                                 "steps": int(ckpt["counters"].get("steps", 0))})
    return EvalResult(metrics, path, traces, rows, artifacts, scale, threads=why, world=world, store=builder.store)


def active_readings(readings: tuple[str, ...], model: torch.nn.Module) -> tuple[str, ...]:
    """``readings`` without argmax for a navigator that only samples (Random, the walker: their
    argmax is a constant action, not a reading of a policy)."""
    if getattr(model, "sampled_only", False):
        return tuple(r for r in readings if r != "argmax") or ("sampled",)
    return tuple(readings)
