"""``akgvp episodes build``: the fixed val / test / zero-shot test episode lists of a world."""

from __future__ import annotations

from ..constants import ZERO_SHOT_HELD_OUT, ZERO_SHOT_SEEN
from ..paths import world_paths
from ..profiles import get_profile
from ..scenes.world import World
from .episodes import SPLIT_FILES, sample_episodes, write_episodes


def register(sub) -> None:
    p = sub.add_parser("episodes", help="fixed evaluation episode lists")
    es = p.add_subparsers(dest="episodes_command", metavar="EPISODES_COMMAND", required=True)
    b = es.add_parser("build", help="write val.json, test.json, zeroshot-test.json and val-seen.json")
    b.add_argument("--profile", default="demo")
    b.add_argument("--world", default="synthetic")
    b.add_argument("--data-root", default=None)
    b.add_argument("--seed", type=int, default=0, help="seed of the episode draw")
    b.set_defaults(func=build)


def build(args) -> int:
    profile = get_profile(args.profile)
    paths = world_paths(args.world, profile.name, args.data_root)
    plan = {
        "val": (profile.scenes("val"), profile.val_episodes_per_type, None),
        "test": (profile.scenes("test"), profile.test_episodes_per_type, None),
        "zeroshot-test": (profile.scenes("test"), profile.test_episodes_per_type, ZERO_SHOT_HELD_OUT),
        "val-seen": (profile.scenes("val"), profile.val_episodes_per_type, ZERO_SHOT_SEEN),
    }
    for split, (names, n, cats) in plan.items():
        world = World.open(paths.scenes, names)
        kwargs = {"categories": cats} if cats else {}
        episodes = sample_episodes(world.scenes, n, args.seed, split, **kwargs)
        header = {"world": args.world, "profile": profile.name, "split": split, "seed": args.seed,
                  "scenes": {s.name: s.digest for s in world.scenes}}
        write_episodes(paths.episodes / SPLIT_FILES[split], episodes, header)
        print(f"{split}: {len(episodes)} episodes -> {paths.episodes / SPLIT_FILES[split]}")
    return 0
