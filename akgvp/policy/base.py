"""The navigator interface and registry.

Every navigator maps a batch of observations and its recurrent state to action logits and a
value. State is a ``dict[str, Tensor]`` of batch-first tensors; rows whose episode just started
(``obs.episode_start``) are re-initialised by :meth:`Navigator.forward` from
:meth:`Navigator.initial_state`, so rollouts never have to know what a navigator remembers.

:meth:`Navigator.sequence` gives the logits and values of a whole rollout at once: the learner
acts step by step without autograd and then recomputes the rollout once with gradients
(:mod:`akgvp.replay`, :mod:`akgvp.rl.a3c`). Its default steps :meth:`Navigator.forward` again;
navigators override it to batch their non-recurrent layers over the rollout's T*B rows.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, fields
from typing import ClassVar

import torch
from pydantic import BaseModel, ConfigDict
from torch import Tensor, nn

State = dict[str, Tensor]


@dataclass
class Obs:
    """One step of observations for a batch of B episodes (all torch tensors, batch first)."""

    #: ``(B, C, 7, 7)`` float32 image feature f_img from the (frozen) encoder's store.
    f_img: Tensor
    #: ``(B, D)`` float32 object feature f_obj of each episode's target (CLIP text: D=1024; one-hot: D=22).
    f_obj: Tensor
    #: ``(B,)`` int64 target category index into CATEGORIES.
    target: Tensor
    #: ``(B,)`` int64 previous action, -1 at the first step of an episode.
    prev_action: Tensor
    #: ``(B,)`` int64 room type index into ROOM_TYPES.
    room_type: Tensor
    #: ``(B, 22)`` bool goal categories visible in the current view (ground-truth detector).
    visible: Tensor
    #: ``(B, D)`` float32 f_(x_t,z_t) of the current view only (eq. 1 without the view average).
    view_feature: Tensor
    #: ``(B,)`` bool the current view sees at least one goal object (else view_feature is 0).
    view_has_object: Tensor
    #: ``(B,)`` bool this is the first step of a new episode.
    episode_start: Tensor
    #: Optional ``(B, H, W, 3)`` uint8 frames, only for navigators with an unfrozen encoder.
    frames: Tensor | None = None
    #: ``(B, 6)`` float32 the action probabilities of the row's previous step, detached; zeros at
    #: an episode's first step (the released agents' ``last_action_probs``). None: not fed back.
    prev_probs: Tensor | None = None
    #: ``(B,)`` int64 GLOBAL state index of each row in the world the rows run in (for oracle
    #: diagnostics only: a navigator that reads it is not a navigator, see ``bind_world``).
    state: Tensor | None = None

    @property
    def batch_size(self) -> int:
        return self.target.shape[0]

    def index(self, rows: Tensor) -> Obs:
        """The sub-batch of ``rows``."""
        return Obs(**{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[rows]) for f in fields(self)})

    @staticmethod
    def cat(steps: list[Obs], skip: tuple[str, ...] = ()) -> Obs:
        """The T steps of a rollout as one batch of T*B rows, time-major (row ``t * B + b``):
        every field, whatever the fields are, except those in ``skip`` (None)."""
        return Obs(**{f.name: (None if f.name in skip or getattr(steps[0], f.name) is None else torch.cat([getattr(o, f.name) for o in steps]))
                      for f in fields(steps[0])})


@dataclass
class NavOutput:
    """``logits (B, 6)``, ``value (B,)``, the next recurrent ``state`` and optional diagnostics."""

    logits: Tensor
    value: Tensor
    state: State
    info: dict[str, Tensor] | None = None


@dataclass(frozen=True)
class InputDims:
    """Shapes a navigator is built for, read from the feature store and the graph artifacts."""

    img_channels: int = 2048
    #: Side of the square f_img map (7 for RN50; smaller for the tiny test encoders).
    img_size: int = 7
    obj_dim: int = 1024
    n_categories: int = 22
    n_room_types: int = 4
    n_actions: int = 6


class NavigatorOptions(BaseModel):
    """Base of each navigator's options (pydantic, unknown keys rejected)."""

    model_config = ConfigDict(extra="forbid")


class Navigator(nn.Module, abc.ABC):
    """Base class: subclasses implement :meth:`initial_state` and :meth:`step`."""

    name: ClassVar[str] = ""
    Options: ClassVar[type[NavigatorOptions]] = NavigatorOptions
    #: The reward terms its released code trains with, for the ``None`` fields of
    #: :class:`akgvp.envs.config.RewardConfig` (``move_bonus``, ``progress``); absent = 0, the
    #: paper's text. ``docs/navigators.md`` names the released file of every entry.
    released_reward: ClassVar[dict[str, float]] = {}
    #: True for a navigator that only acts by sampling (Random, the walker): evaluation skips
    #: its argmax reading (``EvalConfig.readings``), which would be one constant action.
    sampled_only: ClassVar[bool] = False

    @abc.abstractmethod
    def initial_state(self, obs: Obs) -> State:
        """Fresh recurrent state for every row of ``obs`` (room type and target are known)."""

    @abc.abstractmethod
    def step(self, obs: Obs, state: State) -> NavOutput:
        """One decision for every row."""

    def bind_world(self, world) -> None:
        """Called by the episode loops with the :class:`~akgvp.scenes.world.World` the rows run
        in. Navigators ignore it; only an oracle diagnostic (the shortest-path ceiling) reads it."""

    def forward(self, obs: Obs, state: State | None) -> NavOutput:
        if state is None:
            state = self.initial_state(obs)
        elif bool(obs.episode_start.any()):
            state = self._reset_rows(obs, state)
        return self.step(obs, state)

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """``logits (T, B, A)`` and ``value (T, B)`` of a rollout of T steps from ``state``, with
        gradients: :meth:`forward` at each step (rows reset where episodes start). Inside
        ``Recording.replaying`` (the learner's recompute) the random draws of the acting pass are
        replayed; overrides batch what is not recurrent over the T*B rows (same values and
        gradients, up to float rounding)."""
        logits, values = [], []
        for obs in steps:
            out = self(obs, state)
            logits.append(out.logits)
            values.append(out.value)
            state = out.state
        return torch.stack(logits), torch.stack(values)

    @staticmethod
    def rollout_rows(steps: list[Obs], skip: tuple[str, ...] = ()) -> tuple[Obs, Tensor]:
        """For a batched :meth:`sequence`: the rollout as one :class:`Obs` of T*B rows
        (:meth:`Obs.cat`, without the fields in ``skip``: e.g. ``f_img``, whose maps
        ``ImageReducer.sequence`` takes from each step) and ``keep (T, B)`` bool, False where a
        step starts an episode (its recurrent state was reset, so nothing flows back to the step
        before)."""
        obs = Obs.cat(steps, skip)
        return obs, ~obs.episode_start.view(len(steps), -1)

    def _reset_rows(self, obs: Obs, state: State) -> State:
        """``state`` with the rows whose episode starts replaced by :meth:`initial_state` of
        those rows only (per-row, so the same values as a full-batch initial state; out of place,
        so autograd sees it)."""
        rows = obs.episode_start.nonzero().squeeze(1)
        if len(rows) == obs.batch_size:
            return self.initial_state(obs)
        fresh = self.initial_state(obs.index(rows))
        out = {}
        for k, v in state.items():
            dtype = torch.promote_types(v.dtype, fresh[k].dtype)
            out[k] = v.to(dtype).index_put((rows,), fresh[k].to(dtype))
        return out


_REGISTRY: dict[str, type[Navigator]] = {}


def register_navigator(cls: type[Navigator]) -> type[Navigator]:
    """Class decorator: make ``cls`` creatable by ``cls.name`` from specs."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    _REGISTRY[cls.name] = cls
    return cls


def navigator_class(name: str) -> type[Navigator] | None:
    """The registered class called ``name``, or None."""
    _import_builtin()
    return _REGISTRY.get(name)


def navigator_names() -> list[str]:
    _import_builtin()
    return sorted(_REGISTRY)


def create_navigator(name: str, dims: InputDims, options: dict | None = None, **context) -> Navigator:
    """Build the navigator ``name`` with validated ``options``; ``context`` carries artifacts
    some navigators need (``graphs=`` knowledge graphs, ``priors=`` co-occurrence priors, ...)."""
    from ..errors import InputError

    _import_builtin()
    if name not in _REGISTRY:
        raise InputError(None, "navigator", f"one of {sorted(_REGISTRY)}", name)
    cls = _REGISTRY[name]
    opts = cls.Options.model_validate(options or {})
    return cls(dims, opts, **context)


def _import_builtin() -> None:
    import importlib
    import importlib.util

    for mod in ("akgvp.policy.akgvp", "akgvp.policy.baselines"):
        if importlib.util.find_spec(mod) is not None:
            importlib.import_module(mod)
