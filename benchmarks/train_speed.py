"""Training and evaluation speed of AKGVP-Base on this CPU, next to a matmul roof probe.

    .venv/bin/python benchmarks/train_speed.py [--steps 1920] [--envs 16] [--threads 1 2]

Inputs have the paper's shapes (f_img 2048x7x7, f_obj 1024, M=8 zone graphs of 1024-d nodes),
drawn at random over the hand-made toy scenes of ``tests/toys.py``: the benchmark measures the
navigator + A3C loop (compute), not the feature store or the scene generator. Prints training
env-steps/s (fp32 and bf16 autocast), GFLOP per training step (torch's FlopCounterMode), the
achieved GFLOP/s, the fp32/bf16 matmul GFLOP/s of the same process (the roof), and evaluation
env-steps/s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from toys import toy_scene  # noqa: E402

from akgvp.constants import ROOM_TYPES  # noqa: E402
from akgvp.envs.episodes import sample_episodes  # noqa: E402
from akgvp.graph.artifact import KnowledgeGraph  # noqa: E402
from akgvp.graph.observe import view_features  # noqa: E402
from akgvp.policy import create_navigator  # noqa: E402
from akgvp.rl.a3c import Learner, SharedAdam  # noqa: E402
from akgvp.rl.config import EvalConfig, RunConfig  # noqa: E402
from akgvp.rl.evaluate import run_episodes  # noqa: E402
from akgvp.rl.sensors import ObservationBuilder  # noqa: E402
from akgvp.scenes.world import World  # noqa: E402
from akgvp.seeding import rng  # noqa: E402


class RandomStore:
    """Random f_img / f_obj of the paper's shapes for every global state of ``world``."""

    def __init__(self, world: World, channels: int = 2048, dim: int = 1024):
        g = rng(0, "bench")
        self.images = g.random((world.n_states, channels, 7, 7), dtype=np.float32).astype(np.float16)
        self.object_features = g.standard_normal((22, dim)).astype(np.float32)
        self.image_shape = (channels, 7, 7)

    def gather(self, states: np.ndarray) -> np.ndarray:
        return self.images[np.asarray(states)]


def setup(layers: int):
    world = World([toy_scene(f"FloorPlan{i}", 4, 3) for i in (1, 2)])
    store = RandomStore(world)
    g = rng(0, "graphs")
    graphs = {rt: KnowledgeGraph(rt, g.standard_normal((8, 1024)).astype(np.float32), g.random((8, 8)).astype(np.float32)) for rt in ROOM_TYPES}
    builder = ObservationBuilder(world, store, view_features(world, store.object_features))
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {"lstm_layers": layers}, graphs=graphs)
    return world, builder, nav


def matmul_gflops(dtype: torch.dtype, n: int = 1024, reps: int = 10) -> float:
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - t) / 1e9


def train_speed(world, builder, nav, envs: int, steps: int, bf16: bool) -> tuple[float, float]:
    """``(env-steps/s, GFLOP per env step)`` of the in-process A3C learner (fp32 FLOPs counted
    by FlopCounterMode on one update; bf16 runs skip the count)."""
    cfg = RunConfig.model_validate({"train": {"envs_per_worker": envs, "rollout": 30, "bf16": bf16}})
    learner = Learner(cfg, world, builder, nav, nav, SharedAdam(nav.parameters()))
    gflop = float("nan")
    if not bf16:
        learner.start_chunk(0)
        with FlopCounterMode(display=False) as fc:
            n = learner.update()
        gflop = fc.get_total_flops() / n / 1e9
    t = time.perf_counter()
    s = learner.run_chunk(1, 0, steps)
    return s["steps"] / (time.perf_counter() - t), gflop


def eval_speed(world, builder, nav, batch: int, episodes: int) -> float:
    eps = sample_episodes(world.scenes, episodes, 0, "test")
    t = time.perf_counter()
    rows, _ = run_episodes(nav, world, builder, eps, EvalConfig(batch=batch, max_steps=100), seed=0)
    return sum(r["L"] for r in rows) / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1920, help="training env steps per fp32 measurement")
    ap.add_argument("--bf16-steps", type=int, default=480, help="training env steps per bf16 measurement (slow without AMX; 0 = skip)")
    ap.add_argument("--envs", type=int, default=16, help="envs per worker")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts to measure")
    ap.add_argument("--layers", type=int, nargs="+", default=[2, 1], help="LSTM layers (released: 2)")
    ap.add_argument("--eval-episodes", type=int, default=64, help="evaluation episodes (one room type)")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}")
    for threads in args.threads:
        torch.set_num_threads(threads)
        roof32, roof16 = matmul_gflops(torch.float32), matmul_gflops(torch.bfloat16, reps=2)
        print(f"\n[{threads} thread(s)] matmul roof: fp32 {roof32:.1f} GFLOP/s, bf16 {roof16:.1f} GFLOP/s", flush=True)
        for layers in args.layers:
            world, builder, nav = setup(layers)
            sps, gflop = train_speed(world, builder, nav, args.envs, args.steps, False)
            print(f"  train  lstm_layers={layers} fp32: {sps:7.0f} env-steps/s, {gflop:.3f} GFLOP/step, "
                  f"{sps * gflop:5.1f} GFLOP/s ({100 * sps * gflop / roof32:.0f}% of the matmul roof)", flush=True)
            if args.bf16_steps:
                sps16, _ = train_speed(world, builder, nav, args.envs, args.bf16_steps, True)
                print(f"  train  lstm_layers={layers} bf16 autocast: {sps16:7.0f} env-steps/s", flush=True)
            nav.eval()
            print(f"  eval   lstm_layers={layers} fp32 batch 64: {eval_speed(world, builder, nav, 64, args.eval_episodes):7.0f} env-steps/s", flush=True)

if __name__ == "__main__":
    main()
