"""Does bf16 autocast harm learning? Train-episode SR and reward per chunk, fp32 beside bf16.

    .venv/bin/python benchmarks/bf16_learning.py [--seeds 0 1] [--chunks 11]

The toy learning problem of ``tests/test_rl_train.py::test_reward_rises_on_a_toy_scene`` (one
small room whose image features show the visible goals, AKGVP-Base without the graph and the
Done gate, LSTM(64), lr 3e-3, 16 envs, rollout 10, 1,600 env steps per chunk), trained twice
per seed from the same initial weights: once in fp32, once with ``train.bf16``. Prints one row
per chunk: env steps, then SR / mean reward of the chunk's finished training episodes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_rl_toys import toy_setup  # noqa: E402

from akgvp.policy import create_navigator  # noqa: E402
from akgvp.rl.a3c import Learner, SharedAdam  # noqa: E402
from akgvp.rl.config import RunConfig  # noqa: E402

OPTIONS = {"hidden": 64, "lstm_layers": 1, "use_gra": False, "done_gate": False}


def curve(seed: int, bf16: bool, chunks: int) -> list[tuple[float, float]]:
    torch.manual_seed(seed)
    world, builder, _ = toy_setup(3, 2, channels=24, side=2, dim=22, informative=True)
    cfg = RunConfig.model_validate({"seed": seed, "train": {"envs_per_worker": 16, "rollout": 10, "lr": 3e-3, "bf16": bf16}})
    nav = create_navigator("akgvp-base", builder.dims, OPTIONS)
    learner = Learner(cfg, world, builder, nav, nav, SharedAdam(nav.parameters(), lr=3e-3))
    out = []
    for c in range(chunks):
        s = learner.run_chunk(c, c * 1600, (c + 1) * 1600)
        out.append((s["successes"] / s["episodes"], s["reward"] / s["episodes"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--chunks", type=int, default=11)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for seed in args.seeds:
        fp32, bf16 = curve(seed, False, args.chunks), curve(seed, True, args.chunks)
        print(f"seed {seed}: steps   fp32 SR  reward | bf16 SR  reward")
        for c, (a, b) in enumerate(zip(fp32, bf16, strict=True)):
            print(f"        {(c + 1) * 1600:6d}   {a[0]:.3f}  {a[1]:6.2f}  | {b[0]:.3f}  {b[1]:6.2f}")
        last = slice(-3, None)
        print(f"  last 3 chunks: fp32 SR {np.mean([x[0] for x in fp32[last]]):.3f}, bf16 SR {np.mean([x[0] for x in bf16[last]]):.3f}")


if __name__ == "__main__":
    main()
