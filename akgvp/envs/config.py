"""Environment settings (paper IV-A; released code for the optional shaping)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class RewardConfig(BaseModel):
    """Rewards. The paper states only +5 on success and -0.01 per step; the released AKGVP code
    adds +0.01 for MoveAhead and 0.1 x the decrease of the distance to the target (off here)."""

    model_config = ConfigDict(extra="forbid")

    success: float = Field(5.0, description="Reward for Done while a target instance is visible (replaces the step penalty).")
    step: float = Field(-0.01, description="Reward of every other action.")
    shaping: bool = Field(False, description="Add the released code's shaping terms (move bonus, progress).")
    move_bonus: float = Field(0.01, description="With shaping: extra reward for a MoveAhead.")
    progress: float = Field(0.1, description="With shaping: coefficient on max(L*_prev - L*_now, 0) in actions.")
