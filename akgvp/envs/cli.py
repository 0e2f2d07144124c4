"""``akgvp episodes build``: the fixed val / test / zero-shot test episode lists of a world."""

from __future__ import annotations

from ..constants import ZERO_SHOT_HELD_OUT, ZERO_SHOT_SEEN
from ..fields import Seed, arg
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
    b.add_argument("--seed", type=arg(Seed), default=0, help="seed of the episode draw")
    b.set_defaults(func=build)
    i = es.add_parser("import", help="the paper's public episode lists (test_val_split/*.pkl) as our episode lists")
    i.add_argument("dir", metavar="DIR", help="folder of <room_type>_<val|test>_22.pkl (or its parent holding test_val_split/)")
    i.add_argument("--format", required=True, choices=("savn-pkl",), help="savn-pkl: the AKGVP / HOZ / L-sTDE pickles (read by a restricted unpickler)")
    i.add_argument("--profile", default="paper-size")
    i.add_argument("--world", default="savn", help="world whose scene states the entries are mapped onto")
    i.add_argument("--data-root", default=None)
    i.set_defaults(func=import_lists)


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


def import_lists(args) -> int:
    """Map the public pickles onto the world's scenes, check them, write our lists (exit 2 on
    any bad file or refused pickle global, nothing written)."""
    from pathlib import Path

    from .savn_pkl import SceneFolder, import_savn_pkl

    profile = get_profile(args.profile)
    paths = world_paths(args.world, profile.name, args.data_root)
    header = {"world": args.world, "profile": profile.name, "imported_from": str(Path(args.dir).resolve())}
    counts = import_savn_pkl(Path(args.dir), SceneFolder(paths.scenes), paths.episodes, header)
    for split, n in counts.items():
        print(f"{split}: {n} episodes -> {paths.episodes / SPLIT_FILES[split]}")
    return 0
