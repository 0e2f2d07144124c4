"""Where a run's training departs from its row's released code, as named, printable departures.

The released codes (nuoxu/AKGVP, sx-zhang/HOZ, sx-zhang/Layout-based-sTDE; ``utils/command_parser.py``
and ``runners/a3c_train.py``) train with Adam at lr 1e-4, entropy 0.01, 30-step training
episodes and one update per episode (``num_steps`` 50 >= the episode), one episode per worker.
A budget as small as the demo's needs some other settings; each is a departure with a name, which
every table header that shows such a run states (:func:`departures`). The paper-size profile
departs from none of them (``tests/test_spec.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import RunConfig

#: The released training settings (``utils/command_parser.py`` of all three codes).
RELEASED_LR: float = 1e-4
RELEASED_ENTROPY: float = 0.01
RELEASED_EPISODE_STEPS: int = 30


@dataclass(frozen=True)
class Departure:
    """One named departure: ``key`` groups runs, ``label`` is what a table header prints."""

    key: str
    label: str


def departures(cfg: RunConfig, released_reward: dict[str, float] | None = None) -> list[Departure]:
    """The departures of ``cfg`` from its row's released training, in a fixed order. Rows that
    are not trained (Random, the diagnostics) depart from nothing. ``released_reward``: the
    navigator's released terms (default: looked up in the registry)."""
    from ..policy.base import navigator_class

    cls = navigator_class(cfg.navigator.name)
    if cls is not None and cls.sampled_only:
        return []
    tc, out = cfg.train, []
    if tc.lr_final is not None:
        out.append(Departure("lr", f"lr {tc.lr:g} falling linearly to {tc.lr_final:g} (released {RELEASED_LR:g}, constant)"))
    elif tc.lr != RELEASED_LR:
        out.append(Departure("lr", f"lr {tc.lr:g} (released {RELEASED_LR:g})"))
    if tc.rollout < tc.max_episode_steps or tc.envs_per_worker > 1:
        out.append(Departure("updates", f"an update every {tc.rollout} steps of {tc.envs_per_worker} episodes "
                                        "(released: one per episode)"))
    if tc.max_episode_steps != RELEASED_EPISODE_STEPS:
        out.append(Departure("episode", f"{tc.max_episode_steps}-step training episodes (released {RELEASED_EPISODE_STEPS})"))
    if tc.entropy_coef != RELEASED_ENTROPY:
        out.append(Departure("entropy", f"entropy {tc.entropy_coef:g} (released {RELEASED_ENTROPY:g})"))
    if cfg.navigator.options.get("hard_done_mask"):
        out.append(Departure("hard_done_mask", "Done masked while the detector does not report the target (released: its logit is 0)"))
    rel = released_reward if released_reward is not None else (cls.released_reward if cls is not None else {})
    for term in ("move_bonus", "progress"):
        if getattr(tc.rewards, term) != float(rel.get(term, 0.0)):
            out.append(Departure(f"reward.{term}", f"reward {term} {getattr(tc.rewards, term):g} "
                                                   f"(released {float(rel.get(term, 0.0)):g})"))
    return out
