"""Comparison mode: several navigators on the same episode, side by side in one recording.

Each navigator's trace goes under its own root ``ep0003/<label>`` and the blueprint puts the
columns next to each other in one tab per episode; all share the ``step`` timeline, so scrubbing
shows every navigator at the same step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..envs.trace import EpisodeTrace
from .failures import FailureRules
from .record import EpisodeContext, RecordingStats, RecordItem, check_trace, write_recording
from .zones import ZoneLayout


@dataclass(frozen=True)
class EpisodeGroup:
    """One episode (index in the fixed list), its scene and one trace per navigator label.
    ``zones`` (optional, per label) overrides ``context.zones``: each navigator's Z_C / Z_S index
    its own graph's zones."""

    episode: int
    context: EpisodeContext
    traces: dict[str, EpisodeTrace]
    zones: dict[str, ZoneLayout | None] = field(default_factory=dict)

    def context_of(self, label: str) -> EpisodeContext:
        if label not in self.zones:
            return self.context
        return EpisodeContext(self.context.scene, self.context.smap, self.zones[label])

    def check(self) -> None:
        """Every trace fits the scene, and all share the start state and the target (ValueError)."""
        if not self.traces:
            raise ValueError(f"episode {self.episode}: no traces")
        for tr in self.traces.values():
            check_trace(tr, self.context.scene)
        starts = {label: (tr.states[0], tr.target) for label, tr in self.traces.items()}
        if len(set(starts.values())) > 1:
            raise ValueError(f"episode {self.episode}: navigators disagree on (start, target): {starts}")

    def items(self) -> list[RecordItem]:
        self.check()
        return [RecordItem(self.episode, label, tr, self.context_of(label)) for label, tr in self.traces.items()]


def write_comparison(path: str | Path, groups: Sequence[EpisodeGroup], *, jpeg_quality: int = 75,
                     rules: FailureRules | None = None, progress=None) -> RecordingStats:
    """Record every group's navigators side by side (one tab per episode) into ``path``."""
    items = [item for g in groups for item in g.items()]
    return write_recording(path, items, jpeg_quality=jpeg_quality, rules=rules, progress=progress,
                           application_id="akgvp-compare")
