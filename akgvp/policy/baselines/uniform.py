"""``random``: Table I's Random row — every action with probability 1/6, whatever it sees; and
``random-walk-gated``: the diagnostic row "Random walk + Done gate" (ours)."""

from __future__ import annotations

import torch
from pydantic import Field
from torch import nn

from ...constants import DONE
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
    sampled_only = True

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


#: Logit of Done in ``random-walk-gated``: +DONE_LOGIT where the gate opens, -DONE_LOGIT elsewhere
#: (softmax probability of Done ~1 resp. ~0; the moves keep logit 0).
DONE_LOGIT: float = 30.0


class RandomWalkGatedOptions(NavigatorOptions):
    """Options of the ``random-walk-gated`` diagnostic."""

    done_gate: bool = Field(True, description="Done exactly where the detector reports the target (the gate of the gated rows at its limit); false = the uniform Random policy over all six actions.")


@register_navigator
class RandomWalkGatedNavigator(RandomNavigator):
    """Diagnostic row "Random walk + Done gate" (ours, not a row of the paper): uniform over the
    five moves, and Done exactly when the detector reports the target in view — the Done gate of
    the gated rows (:func:`akgvp.policy.common.done_gate` reads the same ``Obs.visible`` of the
    same ``RunConfig.detector``) taken to its limit, with no navigation skill at all. Its SR is
    what the gate and the detector alone give a walker; a gated row must beat it to show that
    it navigates.

    Logits ``(B, 6)``: moves 0, Done ``+30`` where ``visible[target]``, ``-30`` elsewhere.
    Nothing is learnt (the zero anchor of :class:`RandomNavigator`).
    """

    name = "random-walk-gated"
    Options = RandomWalkGatedOptions

    def __init__(self, dims: InputDims, opts: RandomWalkGatedOptions, **_context):
        super().__init__(dims, opts)
        self.opts = opts

    def step(self, obs: Obs, state: State) -> NavOutput:
        out = super().step(obs, state)
        if not self.opts.done_gate:
            return out
        seen = obs.visible.gather(1, obs.target.view(-1, 1))[:, 0]
        logits = out.logits.clone()
        logits[:, DONE] = torch.where(seen, DONE_LOGIT, -DONE_LOGIT)
        return NavOutput(logits, out.value, {})
