"""The three scales of one experiment: ``tiny`` (tests), ``demo`` (a laptop CPU), ``paper-size``.

A profile fixes the world (which scenes, grid, image size) and the default evaluation sizes.
Budgets of training live in the experiment specs, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

from .constants import ROOM_TYPES, scene_name


@dataclass(frozen=True)
class Profile:
    """One scale of the world."""

    name: str
    #: Scene numbers (1..30 within each room type) of the training split.
    train: tuple[int, ...]
    #: Scene numbers of the validation split (odd 21..29 in the public lists).
    val: tuple[int, ...]
    #: Scene numbers of the test split (even 22..30 in the public lists).
    test: tuple[int, ...]
    #: Grid interval in metres (0.5 as the paper's text states; 0.25 as the public offline data).
    grid_size: float
    #: Side of the square RGB frames as rendered (synthetic) or collected (AI2-THOR), pixels.
    image_size: int
    #: Multiplier on the synthetic rooms' sizes (smaller rooms = fewer states).
    room_scale: float
    #: Encoder architecture scale: "full" = the paper's RN50, "tiny" = a narrow net of the same classes.
    encoder_scale: str
    #: Fixed evaluation episodes per room type, test split.
    test_episodes_per_type: int
    #: Fixed evaluation episodes per room type, validation split.
    val_episodes_per_type: int
    #: Default M, K-means zones per room of the knowledge graphs (``akgvp graph build --zones auto``):
    #: HOZ's 8, but 4 for the tiny profile, whose rooms hold fewer than 8 positions.
    zones: int = 8
    #: Evaluation step limits ``(other rooms, living rooms)``, the specs' ``eval.max_steps`` /
    #: ``eval.max_steps_living_room`` (:func:`akgvp.spec.resolve`, layer "world / profile"). The
    #: papers' 100 / 200 are for the public data's 0.25 m grid; on a 0.5 m grid one step covers
    #: twice the distance, so the same limits let a walker cover a room twice as easily.
    eval_steps: tuple[int, int] = (100, 200)
    #: Side of the frames the synthetic scenes store, pixels (None: ``image_size``). Rendered at
    #: ``image_size`` and resized with the encoders' own resampling
    #: (:func:`akgvp.scenes.synthetic.render.resize_frames`), so a store at the encoders' input
    #: holds what they would have seen, at a fraction of the disk.
    frame_size: int | None = None

    @property
    def stored_frame_size(self) -> int:
        """Side of the frames in this profile's synthetic scenes."""
        return self.image_size if self.frame_size is None else self.frame_size

    def scenes(self, split: str, room_types: tuple[str, ...] = ROOM_TYPES) -> list[str]:
        """Scene names of ``split`` ("train" | "val" | "test"), room types in order."""
        numbers = {"train": self.train, "val": self.val, "test": self.test}[split]
        return [scene_name(rt, n) for rt in room_types for n in numbers]

    def all_scenes(self) -> list[str]:
        return [s for split in ("train", "val", "test") for s in self.scenes(split)]

    def split_of(self, name: str) -> str:
        for split in ("train", "val", "test"):
            if name in self.scenes(split):
                return split
        raise KeyError(name)


PROFILES: dict[str, Profile] = {
    "tiny": Profile(
        name="tiny", train=(1, 2), val=(21,), test=(22,), grid_size=0.5, image_size=64,
        room_scale=0.6, encoder_scale="tiny", test_episodes_per_type=8, val_episodes_per_type=4, zones=4,
    ),
    "demo": Profile(
        name="demo", train=tuple(range(1, 9)), val=(21, 23), test=(22, 24), grid_size=0.25,
        image_size=224, room_scale=1.0, encoder_scale="tiny", test_episodes_per_type=250,
        # 400 validation episodes: a budget is at the plateau when the last two validations agree
        # within 3 points of SR, which 200 episodes (about +-3 points of noise) cannot tell
        val_episodes_per_type=100,
        # The public data's 0.25 m grid and the papers' 100 / 200 evaluation steps, so that the
        # demo separates navigators. On the 0.5 m grid "Random walk + Done gate" with the oracle detector reached
        # 69 % SR at 100 / 200 and 53 % at 50 / 100, more than half of the best row's, so the
        # demo could not tell navigators apart (docs/harness.md). Frames are stored at the tiny
        # encoders' 64 px input (the demo's encoder_scale): four times the states at 1/12 the
        # pixels each. `-S encoder_scale=full` would upsample them to RN50's 224: use paper-size.
        frame_size=64,
    ),
    "paper-size": Profile(
        name="paper-size", train=tuple(range(1, 21)), val=(21, 23, 25, 27, 29),
        test=(22, 24, 26, 28, 30), grid_size=0.25, image_size=224, room_scale=1.0,
        encoder_scale="full", test_episodes_per_type=250, val_episodes_per_type=50,
    ),
}
PROFILES["paper"] = PROFILES["paper-size"]


def get_profile(name: str) -> Profile:
    """The profile called ``name``; an unknown name is an :class:`~akgvp.errors.InputError`."""
    from .errors import InputError

    if name not in PROFILES:
        raise InputError(None, "profile", f"one of {sorted(PROFILES)}", name)
    return PROFILES[name]
