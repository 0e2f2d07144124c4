"""``akgvp train CONFIG.yaml --run-dir D [--resume]`` and ``akgvp evaluate --run-dir D``."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from pydantic import ValidationError

from ..errors import InputError, from_validation
from ..fields import Seed, arg
from ..io import expect_path, read_yaml
from .config import RunConfig


def load_run_config(path: str | Path) -> RunConfig:
    """Read a RunConfig YAML (safe loader, a key given twice refused); errors name the file and the field."""
    path = Path(path)
    data = read_yaml(path, "a RunConfig YAML file")
    if not isinstance(data, dict):
        raise InputError(path, "(top level)", "a mapping of RunConfig fields", type(data).__name__)
    try:
        return RunConfig.model_validate(data)
    except ValidationError as e:
        raise from_validation(path, e, model=RunConfig) from None


def _train(args) -> int:
    from .train import train

    cfg = load_run_config(args.config)
    run_dir = expect_path(args.run_dir, "--run-dir", "out-dir", "a run folder (checkpoints, curves)")
    if not args.resume and (run_dir / "checkpoints" / "last.pt").is_file():
        raise InputError(run_dir, "--run-dir", "an empty run folder (or --resume to continue it)", "a folder with checkpoints")
    result = train(cfg, run_dir, log=_printer(args.quiet), resume=args.resume)
    print(f"trained {result.steps} steps; best checkpoint {result.best_checkpoint}")
    return 0


def _printer(quiet: bool):
    if quiet:
        return None

    def log(point: dict[str, float], steps: int) -> None:
        shown = " ".join(f"{k}={v:.3g}" for k, v in point.items() if k != "steps")
        print(f"[{steps}] {shown}", flush=True)

    return log


def _checkpoint(run_dir: Path, which: str) -> Path:
    """best | last | PATH; a FINISHED run's checkpoint is found through its MLflow pointer."""
    from .checkpoint import resolve_checkpoint

    return resolve_checkpoint(run_dir / "checkpoints" / f"{which}.pt" if which in ("best", "last") else Path(which))


def _evaluate(args) -> int:
    from .evaluate import evaluate

    run_dir = expect_path(args.run_dir, "--run-dir", "dir", "a trained run folder (`akgvp train --run-dir`)")
    cfg_path = expect_path(run_dir / "config.json", "config", "file", "the config.json of a trained run")
    try:
        cfg = RunConfig.model_validate_json(cfg_path.read_text())
    except ValidationError as e:
        raise from_validation(cfg_path, e, model=RunConfig) from None
    update = {k: v for k, v in {"episodes": args.episodes, "readings": _readings(args.readings)}.items() if v is not None}
    cfg = cfg.model_copy(update={"eval": cfg.eval.model_copy(update=update)})
    if args.seed is not None:
        cfg = cfg.model_copy(update={"seed": args.seed})
    out = Path(args.out) if args.out else run_dir / "eval" / f"{cfg.eval.episodes}-{args.checkpoint if args.checkpoint in ('best', 'last') else 'custom'}"
    expect_path(out, "--out" if args.out else "--run-dir", "out-dir", "a folder to write the evaluation into")
    record = _record_indices(args.record)
    result = evaluate(_checkpoint(run_dir, args.checkpoint), cfg, out, record=record)
    print(f"evaluate: {result.threads}", file=sys.stderr)
    print(json.dumps({k: round(v, 4) if math.isfinite(v) else None for k, v in result.metrics.items()}))
    print(f"per-episode CSV: {result.csv}")
    if len(result.tde_scale):
        from .tde import describe

        print(describe(result.tde_scale))
        print(f"TDE-scale histogram: {', '.join(map(str, result.artifacts))}")
    if record:  # the command layer may reach the viz package; akgvp.rl itself never does
        from ..viz.runs import record_traces

        stats = record_traces(cfg, result.traces, out / "episodes.rrd", world=result.world, store=result.store)
        print(f"Rerun recording: {out / 'episodes.rrd'} ({stats.bytes} bytes, {stats.steps} steps)")
    return 0


def _readings(text: str | None) -> tuple[str, ...] | None:
    """``"sampled,argmax" -> ("sampled", "argmax")``; anything else is an InputError naming ``--readings``."""
    from .config import READINGS

    if text is None:
        return None
    out = tuple(x.strip() for x in text.split(","))
    if not out or any(r not in READINGS for r in out) or len(set(out)) != len(out):
        raise InputError(None, "--readings", f"distinct comma-separated readings among {', '.join(READINGS)}", text)
    return out


def _record_indices(text: str | None) -> list[int] | None:
    """``"0,3,7" -> [0, 3, 7]``; anything else is an InputError naming ``--record``."""
    if not text:
        return None
    try:
        out = [int(x) for x in text.split(",")]
    except ValueError:
        raise InputError(None, "--record", "comma-separated episode indices, e.g. 0,3,7", text) from None
    if min(out) < 0:
        raise InputError(None, "--record", "episode indices >= 0", text)
    return out


def register(subparsers) -> None:
    t = subparsers.add_parser("train", help="A3C training of one run (RunConfig YAML)")
    t.add_argument("config", help="RunConfig YAML")
    t.add_argument("--run-dir", required=True, help="run folder (checkpoints, curves)")
    t.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    t.add_argument("--quiet", action="store_true", help="no per-chunk log lines")
    t.set_defaults(func=_train)
    e = subparsers.add_parser("evaluate", help="evaluate a trained run on a fixed episode list")
    e.add_argument("--run-dir", required=True, help="a trained run folder")
    e.add_argument("--checkpoint", default="best", help="best | last | PATH (default best-on-val)")
    e.add_argument("--episodes", choices=("test", "val", "zeroshot-test", "val-seen"), default=None, help="episode list (default: the run's eval.episodes)")
    e.add_argument("--readings", default=None, help="comma-separated readings of the policy, the first primary: sampled,argmax (default: the run's eval.readings)")
    e.add_argument("--seed", type=arg(Seed), default=None, help="evaluation seed (default: the run's seed)")
    e.add_argument("--record", default=None, help="comma-separated episode indices to record to <out>/episodes.rrd (Rerun)")
    e.add_argument("--out", default=None, help="output folder (default RUN/eval/<episodes>-<checkpoint>)")
    e.set_defaults(func=_evaluate)
