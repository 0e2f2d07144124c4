"""``akgvp scenes ...``: the scene back ends each add their sub-commands here.

A back-end module lists in :data:`SCENE_COMMAND_MODULES` exposes ``register(scene_subparsers)``.
"""

from __future__ import annotations

import importlib
import importlib.util

SCENE_COMMAND_MODULES: tuple[str, ...] = (
    "akgvp.scenes.synthetic.commands",  # build, show, verify
    "akgvp.scenes.thor.commands",  # collect --backend thor
    "akgvp.scenes.savn.commands",  # import / export --format savn
)


def register(sub) -> None:
    p = sub.add_parser("scenes", help="build, collect, import, export and look at scenes")
    scene_sub = p.add_subparsers(dest="scenes_command", metavar="SCENES_COMMAND", required=True)
    for name in SCENE_COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(scene_sub)
