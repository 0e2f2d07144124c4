"""``random``: Table I's Random row — every action with probability 1/6, whatever it sees."""

from __future__ import annotations

import torch
from torch import nn

from ..base import InputDims, Navigator, NavigatorOptions, NavOutput, Obs, State, register_navigator


@register_navigator
class RandomNavigator(Navigator):
    """Uniform over the six actions (paper Table I "Random"; the HOZ/L-sTDE repos have no code
    for it, the row is the uniform policy).

    What differs: nothing is learnt. It carries one zero parameter that enters the outputs times
    zero, so the shared A3C loop and checkpoints work unchanged; its gradient is exactly 0 and
    training leaves the policy uniform. Logits ``(B, 6)`` are all zero, value ``(B,)`` is zero,
    and the state is empty.
    """

    name = "random"
    Options = NavigatorOptions

    def __init__(self, dims: InputDims, opts: NavigatorOptions, **_context):
        super().__init__()
        self.n_actions = dims.n_actions
        self.anchor = nn.Parameter(torch.zeros(()))

    def initial_state(self, obs: Obs) -> State:
        return {}

    def step(self, obs: Obs, state: State) -> NavOutput:
        zero = self.anchor * 0.0
        logits = torch.zeros(obs.batch_size, self.n_actions, device=obs.target.device) + zero
        value = torch.zeros(obs.batch_size, device=obs.target.device) + zero
        return NavOutput(logits, value, {})
