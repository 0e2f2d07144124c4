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

from .errors import (
    DISK_SPACE,
    InputError,
    Interrupted,
    disk_full,
    interrupt_on_sigterm,
    is_disk_full,
)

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
    interrupt_on_sigterm()
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"akgvp: error: {_with_output_options(e, args)}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk anywhere (scenes build, train, ...): name the file
        if not is_disk_full(e):
            raise
        print(f"akgvp: error: {_with_output_options(disk_full(e.filename or '<unknown file>'), args)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM (turned into Interrupted by the handler above)
        print(f"akgvp: interrupted{f' by {e}' if isinstance(e, Interrupted) else ''} (rerun the same command to resume)",
              file=sys.stderr)
        return 128 + getattr(e, "signum", 2)


#: Options that say where a command writes, as ``argparse`` stores them.
OUTPUT_OPTIONS = ("data_root", "runs_root", "run_dir", "out", "figures", "rrd")


def _with_output_options(e: InputError, args: argparse.Namespace) -> InputError:
    """A full-disk error with the options of *this* command that write elsewhere (``akgvp train``
    has ``--run-dir``, not ``--data-root``); any other error as it is."""
    if e.field != DISK_SPACE:
        return e
    flags = [f"--{k.replace('_', '-')}" for k in OUTPUT_OPTIONS if k in vars(args)]
    tail = f", or pass another {' / '.join(flags)}" if flags else ""
    return InputError(e.file, e.field, e.expected.removesuffix(")") + tail + ")", e.got)


if __name__ == "__main__":
    sys.exit(main())
