"""What the total direct effect of a trained CI navigator changes: |fact - counterfact| and actions.

    .venv/bin/python benchmarks/tde_effect.py runs/lc15/akgvp-ci-s0 [--checkpoint best] [--every 5]

Runs the run's evaluation list (every ``--every``-th episode) with the run's config and prints,
over the steps where the TDE scale s > 0 (the counterfactual acts): how far the counterfactual
logits are from the factual ones (max over actions of |fact - cf|), how large the factual logits
are, and at how many of those steps the argmax action changes. A CI navigator whose counterfactual
(f_img removed) leaves its logits where they were is its base model at evaluation, whatever s is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

import akgvp.policy.akgvp as ci_module
from akgvp.errors import InputError
from akgvp.rl.checkpoint import load_checkpoint
from akgvp.rl.config import RunConfig
from akgvp.rl.context import open_episodes, open_training
from akgvp.rl.evaluate import run_episodes


def measure(run_dir: Path, checkpoint: str, every: int) -> dict[str, float]:
    cfg_file = run_dir / "config.json"
    if not cfg_file.is_file():
        raise InputError(cfg_file, "config", "the config.json of a trained run", "missing")
    cfg = RunConfig.model_validate_json(cfg_file.read_text())
    model = open_training(cfg).make_navigator()
    model.load_state_dict(load_checkpoint(run_dir / "checkpoints" / f"{checkpoint}.pt")["model"])
    episodes, world, builder = open_episodes(cfg, cfg.eval.episodes)
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    tde_logits = ci_module.tde_logits

    def spy(fact, cf, s):
        out = tde_logits(fact, cf, s)
        pos = s > 0
        if pos.any():
            seen.append(((fact - cf)[pos].abs().amax(1).numpy(), fact[pos].abs().amax(1).numpy(),
                         (fact[pos].argmax(1) != out[pos].argmax(1)).numpy()))
        return out

    ci_module.tde_logits = spy
    try:
        run_episodes(model, world, builder, episodes[::every], cfg.eval, seed=cfg.seed)
    finally:
        ci_module.tde_logits = tde_logits
    if not seen:
        return {"steps_s_pos": 0.0}
    d, f, changed = (np.concatenate(x) for x in zip(*seen, strict=True))
    return {"steps_s_pos": float(len(d)), "diff_median": float(np.median(d)), "diff_p90": float(np.quantile(d, 0.9)),
            "diff_max": float(d.max()), "fact_median": float(np.median(f)), "argmax_changed": float(changed.mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--checkpoint", default="best")
    p.add_argument("--every", type=int, default=5, help="use every N-th episode of the list")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        m = measure(args.run_dir, args.checkpoint, args.every)
    except InputError as e:
        print(f"tde_effect: error: {e}", file=sys.stderr)
        return 2
    if not m["steps_s_pos"]:
        print("no step with s > 0: the counterfactual never acted")
        return 0
    print(f"steps with s > 0: {int(m['steps_s_pos'])}; max_a |fact - cf|: median {m['diff_median']:.3g}, "
          f"p90 {m['diff_p90']:.3g}, max {m['diff_max']:.3g}; max_a |fact|: median {m['fact_median']:.3g}; "
          f"argmax action changed at {100 * m['argmax_changed']:.2f} % of them")
    return 0


if __name__ == "__main__":
    sys.exit(main())
