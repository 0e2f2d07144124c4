"""Environment settings: the rewards of a training episode (paper IV-A; the released codes'
``judge()`` for the two terms the paper does not state)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from ..fields import Float


class RewardConfig(BaseModel):
    """Rewards of one step. The paper states +5 on success and -0.01 per step. The released
    codes' ``judge()`` (``episodes/basic_episode.py`` of nuoxu/AKGVP, sx-zhang/HOZ,
    sx-zhang/Layout-based-sTDE) add two terms, whose values differ by row: ``None`` means "the
    navigator's released value" (:attr:`akgvp.policy.base.Navigator.released_reward`), filled in
    when a :class:`~akgvp.rl.config.RunConfig` is validated; a number is an explicit setting.
    Alone (no navigator), ``None`` is 0: the paper's text.

    Neither term rewards turning in place: a rotation or a look changes neither the position nor
    the distance, so it earns exactly ``step``."""

    model_config = ConfigDict(extra="forbid")

    success: Float = Field(5.0, description="Reward for Done while a target instance is visible (replaces every other term of that step).")
    step: Float = Field(-0.01, description="Reward of every other action (a Done without the target included).")
    move_bonus: Float | None = Field(None, description="Added for every MoveAhead, successful or not (released judge(): +0.01 in all three codes, so a move nets 0). None: the navigator's released value.")
    progress: Float | None = Field(None, ge=0, description="Coefficient c of the distance term c * max(d_prev - d_now, 0), d the xz distance (m) from the agent to the nearest instance of the target; 0 on an episode's first action (released distance_reward(): 0.1 in AKGVP and L-sTDE, absent in HOZ). None: the navigator's released value.")

    def resolved(self, released: dict[str, float]) -> RewardConfig:
        """This config with every ``None`` term taken from ``released`` (absent there: 0.0)."""
        fill = {k: float(released.get(k, 0.0)) for k in ("move_bonus", "progress") if getattr(self, k) is None}
        return self.model_copy(update=fill)
