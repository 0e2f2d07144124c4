"""Table III's "frozen: no" rows: the aligned encoder's trunk trained inside the A3C loop.

:class:`EncoderInTheLoop` wraps any navigator. Its observations carry the RGB frames
(``Obs.frames (B, H, W, 3)`` uint8, :class:`akgvp.rl.sensors.ObservationBuilder` with
``frames=True``); each step computes f_img = trunk(frames) ``(B, C, h, w)`` with gradients and
hands the navigator the same :class:`Obs` it would read from the feature store. The trunk is a
submodule, so the shared model, the shared Adam, the checkpoints and the evaluator all carry it.
BatchNorm statistics stay frozen (:class:`akgvp.encoders.base.FrozenBatchNormMixin`); the text
encoder (f_obj) stays frozen, as in the paper's ablation, which fine-tunes the image encoder.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import Tensor, nn

from .base import Navigator, NavOutput, Obs, State


class EncoderInTheLoop(Navigator):
    """``navigator`` fed by a trainable image ``trunk`` (uint8 ``(B, H, W, 3)`` -> ``(B, C, h, w)``)."""

    def __init__(self, navigator: Navigator, trunk: nn.Module):
        super().__init__()
        self.navigator, self.trunk = navigator, trunk

    def initial_state(self, obs: Obs) -> State:
        return self.navigator.initial_state(obs)

    def bind_world(self, world) -> None:
        self.navigator.bind_world(world)

    def step(self, obs: Obs, state: State) -> NavOutput:
        return self.navigator.step(replace(obs, f_img=self.trunk(self._frames(obs)).float()), state)

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """The trunk over the frames of all T*B rows at once, then the navigator's own sequence."""
        f_img = self.trunk(torch.cat([self._frames(o) for o in steps])).float().split(steps[0].batch_size)
        return self.navigator.sequence([replace(o, f_img=f) for o, f in zip(steps, f_img, strict=True)], state)

    @staticmethod
    def _frames(obs: Obs) -> Tensor:
        if obs.frames is None:
            raise ValueError("an unfrozen encoder needs Obs.frames (ObservationBuilder(frames=True))")
        return obs.frames
