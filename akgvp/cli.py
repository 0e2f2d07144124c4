"""The ``akgvp`` command. Each stage registers its own sub-commands.

A stage module exposes ``register(subparsers)`` which adds its parsers and sets ``func`` on
each; ``func(args) -> int`` is the exit status. Bad input (:class:`~akgvp.errors.InputError`)
prints one line naming the file and field and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from .errors import InputError, disk_full, is_disk_full

#: Modules that contribute sub-commands, in pipeline order.
COMMAND_MODULES: tuple[str, ...] = (
    "akgvp.scenes.cli",
    "akgvp.envs.cli",
    "akgvp.pretrain.cli",
    "akgvp.encoders.cli",
    "akgvp.graph.cli",
    "akgvp.rl.cli",
    "akgvp.harness.cli",
    "akgvp.viz.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="akgvp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"akgvp {__import__('akgvp').__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"akgvp: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk anywhere (scenes build, train, ...): name the file
        if not is_disk_full(e):
            raise
        print(f"akgvp: error: {disk_full(e.filename or '<unknown file>')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("akgvp: interrupted (rerun the same command to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
