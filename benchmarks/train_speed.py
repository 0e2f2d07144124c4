"""Training and evaluation speed of AKGVP-Base at the demo's and the paper's shapes, next to a
matmul roof probe, all from one run; with ``--ab TREE`` against another checkout of the code,
measured alternately, and the acceptance figures of the rollout-recomputing learner.

    .venv/bin/python benchmarks/train_speed.py                      # both shapes, all layouts
    .venv/bin/python benchmarks/train_speed.py --shapes paper --layouts 1x1 --device cuda
    .venv/bin/python benchmarks/train_speed.py --compete            # with a competing process
    .venv/bin/python benchmarks/train_speed.py --ab /work/wt-fa8b9a3 --repeats 2   # A/B + acceptance

``--ab TREE``: every figure (training 1x1 and 2run, evaluation at batch 64, both shapes) is taken
in a fresh process, once with the ``akgvp`` package of TREE (e.g. ``git worktree add TREE
fa8b9a3``) and once with this checkout's, in alternating order, ``--repeats`` times; each process
probes the one-thread fp32 matmul roof right before it measures. It prints the medians, the
ratio new / TREE, the share of the roof (by the GFLOP per env step of one forward, backward and
Adam step, FlopCounterMode on the taped learner, i.e. the work the learning itself needs) and
each acceptance target with pass / FAIL.

Shapes: ``demo`` = the demo's tiny-scale CLIP features (f_img 512x2x2) and rollout 10;
``paper`` = f_img 2048x7x7 and rollout 30. Both: f_obj 1024, M=8 zone graphs of 1024-d nodes,
2-layer LSTM(512), 16 envs per worker, drawn at random over the toy scenes of ``tests/toys.py``
(the benchmark measures the navigator + A3C loop, not the feature store or the scene generator).
Layouts ``WxT`` = W Hogwild worker processes of T torch threads each (``train.workers`` x
``train.threads``); 2x1 runs the real :class:`~akgvp.rl.a3c.Learner` in two spawned processes
on one shared model and shared Adam; ``Nrun`` = N independent one-thread runs side by side,
each with its own model and Adam (how ``make demo`` uses two cores: two ``workers: 1`` runs).
Prints env-steps/s by wall clock (and, for one process, per CPU-second of this process, which
other users' load disturbs less), GFLOP per env step (FlopCounterMode), the achieved share of the same process's fp32 / bf16 matmul roof, and
evaluation env-steps/s at batch 64. Print ``uptime`` beside the figures: the machine is shared.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import akgvp  # noqa: F401  (before torch: sets OMP_WAIT_POLICY before libgomp loads)

# isort: split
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
from akgvp.provenance import cpu_model  # noqa: E402
from akgvp.rl.a3c import Learner, SharedAdam  # noqa: E402
from akgvp.rl.config import EvalConfig, RunConfig  # noqa: E402
from akgvp.rl.device import resolve_device  # noqa: E402
from akgvp.rl.evaluate import run_episodes  # noqa: E402
from akgvp.rl.sensors import ObservationBuilder  # noqa: E402
from akgvp.scenes.world import World  # noqa: E402
from akgvp.seeding import rng  # noqa: E402

try:
    from akgvp import kernels  # noqa: E402

    if Path(kernels.__file__).parent != Path(akgvp.__file__).parent:  # an editable install's, not TREE's own
        kernels = None
except ImportError:  # an older checkout (--ab TREE): every product is torch's own
    kernels = None

#: Which library computes the fp32 products (``train.matmul``): ``--matmul``, passed on to the
#: spawned and ``--measure`` processes by this variable.
MATMUL_ENV = "AKGVP_BENCH_MATMUL"


def use_matmul() -> str:
    """Set this process's product backend as ``--matmul`` asked; returns its name."""
    if kernels is None:
        return "torch (this checkout has no akgvp.kernels)"
    spec = os.environ.get(MATMUL_ENV, "auto")
    try:
        kernels.set_backend(kernels.resolve(spec))
    except ValueError:
        raise SystemExit(f"{MATMUL_ENV}: expected auto, torch or onednn, got {spec!r}") from None
    return kernels.active()

#: (f_img channels, f_img side, rollout) of each shape set.
SHAPES = {"demo": (512, 2, 10), "paper": (2048, 7, 30)}
#: Envs per worker (the specs' ``envs_per_worker``).
DEFAULT_ENVS = 16


class RandomStore:
    """Random f_img / f_obj of the given shape for every global state of ``world``."""

    def __init__(self, world: World, channels: int = 2048, side: int = 7, dim: int = 1024):
        g = rng(0, "bench")
        self.images = g.random((world.n_states, channels, side, side), dtype=np.float32).astype(np.float16)
        self.object_features = g.standard_normal((22, dim)).astype(np.float32)
        self.image_shape = (channels, side, side)

    def gather(self, states: np.ndarray) -> np.ndarray:
        return self.images[np.asarray(states)]


def setup(shape: str, layers: int = 2):
    """``(world, builder, navigator)`` at ``shape``'s sizes (same weights every call)."""
    channels, side, _ = SHAPES[shape]
    world = World([toy_scene(f"FloorPlan{i}", 4, 3) for i in (1, 2)])
    store = RandomStore(world, channels, side)
    g = rng(0, "graphs")
    graphs = {rt: KnowledgeGraph(rt, g.standard_normal((8, 1024)).astype(np.float32), g.random((8, 8)).astype(np.float32)) for rt in ROOM_TYPES}
    builder = ObservationBuilder(world, store, view_features(world, store.object_features))
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {"lstm_layers": layers}, graphs=graphs)
    return world, builder, nav


def run_cfg(shape: str, envs: int, bf16: bool, device: str = "cpu") -> RunConfig:
    return RunConfig.model_validate({"train": {"envs_per_worker": envs, "rollout": SHAPES[shape][2], "bf16": bf16, "device": device}})


def matmul_gflops(dtype: torch.dtype, device: torch.device, n: int = 1024, reps: int = 10) -> float:
    """The matmul roof: GFLOP/s of an ``n``-square product, the best of the libraries this
    process can multiply with (torch's BLAS; on the CPU in fp32 also oneDNN, :mod:`akgvp.kernels`),
    so that a learner using the faster one is not measured against the slower one's roof."""
    return max(_product_gflops(dtype, device, n, reps, lib) for lib in _libraries(dtype, device))


def _libraries(dtype: torch.dtype, device: torch.device) -> tuple[str, ...]:
    if device.type != "cpu" or dtype != torch.float32 or not torch.backends.mkldnn.is_available():
        return ("torch",)
    return ("torch", "onednn")  # the roof of both, whichever checkout this process imports


def _product_gflops(dtype: torch.dtype, device: torch.device, n: int, reps: int, lib: str, rows: int | None = None) -> float:
    """GFLOP/s of ``(rows or n, n) @ (n, n)`` by ``lib`` (dense operands)."""
    m = rows or n
    a, b = torch.randn(m, n, device=device).to(dtype), torch.randn(n, n, device=device).to(dtype)
    if lib == "onednn":
        bt = b.t()
        def f():
            return torch.ops.mkldnn._linear_pointwise(a, bt, None, "none", [], "")
    else:
        def f():
            return a @ b
    f()
    _sync(device)
    t = time.perf_counter()
    for _ in range(reps):
        f()
    _sync(device)
    return 2 * m * n * n * reps / (time.perf_counter() - t) / 1e9


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def gflop_per_step(shape: str, envs: int, taped: bool = True) -> float:
    """fp32 GFLOP of one env step of training, by FlopCounterMode: with ``taped`` the work the
    learning needs (one forward, one backward, Adam); else what the default learner computes."""
    world, builder, nav = setup(shape)
    learner = Learner(run_cfg(shape, envs, False), world, builder, nav, nav, SharedAdam(nav.parameters()), taped=taped)
    learner.start_chunk(0)
    with FlopCounterMode(display=False) as fc, (kernels.using("torch") if kernels else contextlib.nullcontext()):  # oneDNN's op is not counted
        n = learner.update()
    return fc.get_total_flops() / n / 1e9


def train_one_process(shape: str, envs: int, steps: int, bf16: bool, threads: int, device: torch.device) -> tuple[float, float]:
    """``(env-steps/s wall, env-steps per CPU-s)`` of the in-process learner (one worker)."""
    torch.set_num_threads(threads)
    use_matmul()
    world, builder, nav = setup(shape)
    nav.to(device)
    learner = Learner(run_cfg(shape, envs, bf16, str(device)), world, builder, nav, nav, SharedAdam(nav.parameters()))
    learner.run_chunk(0, 0, 1)  # warm-up: one update
    _sync(device)
    t, c = time.perf_counter(), time.process_time()
    s = learner.run_chunk(1, 0, steps)
    _sync(device)
    return s["steps"] / (time.perf_counter() - t), s["steps"] / (time.process_time() - c)


def _hogwild_worker(worker: int, shape: str, envs: int, steps: int, bf16: bool, threads: int, shared, optimizer, counter, barrier, out) -> None:
    torch.set_num_threads(threads)
    use_matmul()
    world, builder, local = setup(shape)
    local.load_state_dict(shared.state_dict())
    learner = Learner(run_cfg(shape, envs, bf16), world, builder, local, shared, optimizer, worker)
    learner.run_chunk(0, 0, 1)  # warm-up
    barrier.wait()
    t = time.perf_counter()
    learner.run_chunk(1, 0, steps, counter)
    out.put(time.perf_counter() - t)


def _spawn_all(target, arg_lists: list[tuple]) -> list:
    """Start one spawned process per argument tuple (each gets a start barrier and a result
    queue appended), wait for all, return their results."""
    mp = torch.multiprocessing.get_context("spawn")
    barrier, out = mp.Barrier(len(arg_lists)), mp.Queue()
    procs = [mp.Process(target=target, args=(*a, barrier, out)) for a in arg_lists]
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return results


def train_hogwild(shape: str, envs: int, steps: int, bf16: bool, workers: int, threads: int) -> float:
    """Aggregate env-steps/s (wall) of ``workers`` spawned Learner processes on one shared model."""
    _, _, shared = setup(shape)
    shared.share_memory()
    optimizer = SharedAdam(shared.parameters()).share_memory()
    counter = torch.multiprocessing.get_context("spawn").Value("q", 0)
    seconds = _spawn_all(_hogwild_worker, [(w, shape, envs, steps, bf16, threads, shared, optimizer, counter) for w in range(workers)])
    return counter.value / max(seconds)


def _run_worker(shape: str, envs: int, steps: int, bf16: bool, barrier, out) -> None:
    torch.set_num_threads(1)
    use_matmul()
    world, builder, nav = setup(shape)
    learner = Learner(run_cfg(shape, envs, bf16), world, builder, nav, nav, SharedAdam(nav.parameters()))
    learner.run_chunk(0, 0, 1)  # warm-up
    barrier.wait()
    t = time.perf_counter()
    s = learner.run_chunk(1, 0, steps)
    out.put((s["steps"], time.perf_counter() - t))


def train_side_by_side(shape: str, envs: int, steps: int, bf16: bool, runs: int) -> float:
    """Aggregate env-steps/s (wall) of ``runs`` independent one-thread runs at once, each with its
    own model and Adam: what ``make demo`` does with two 1-worker runs (``--jobs 2``)."""
    res = _spawn_all(_run_worker, [(shape, envs, steps // runs, bf16) for _ in range(runs)])
    return sum(n for n, _ in res) / max(sec for _, sec in res)


def eval_speed(shape: str, batch: int, episodes: int, threads: int, device: torch.device, bf16: bool = False) -> tuple[float, float]:
    """``(env-steps/s wall, env-steps per CPU-s)`` of :func:`run_episodes` at ``batch``."""
    torch.set_num_threads(threads)
    use_matmul()
    world, builder, nav = setup(shape)
    nav.to(device).eval()
    eps = sample_episodes(world.scenes, episodes, 0, "test")
    ec = EvalConfig(batch=batch, max_steps=100)
    run_episodes(nav, world, builder, eps[:batch], ec, seed=1, bf16=bf16)  # warm-up
    t, c = time.perf_counter(), time.process_time()
    rows, _ = run_episodes(nav, world, builder, eps, ec, seed=0, bf16=bf16)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    n = sum(r["L"] for r in rows)
    return n / wall, n / cpu, n / _forward_calls(rows, batch)


def _forward_calls(rows: list[dict], batch: int) -> int:
    """How many batched forward passes the evaluation of ``rows`` took (slots refill in list
    order, so this replays the slot schedule of :class:`~akgvp.envs.vec.VecObjectNav`)."""
    free = np.zeros(batch, dtype=np.int64)  # step at which each slot is free again
    for r in rows:
        i = int(free.argmin())
        free[i] += r["L"]
    return int(free.max())


def competitor() -> subprocess.Popen:
    """Another CPU-bound process (one thread of fp32 matmuls) for the loaded measurements."""
    code = "import torch\ntorch.set_num_threads(1)\na=torch.randn(512,512)\nwhile True: a@a"
    return subprocess.Popen([sys.executable, "-c", code])


def _layout(text: str) -> tuple[int, int]:
    """``(processes, threads each)`` of ``WxT`` (W Hogwild workers) or ``Nrun`` (N 1-thread runs)."""
    if text.endswith("run"):
        return int(text[:-3]), 1
    w, t = text.split("x")
    return int(w), int(t)


def measure_shape(shape: str, args, device: torch.device) -> dict:
    """All figures of one shape set; prints them as it goes."""
    res: dict = {"gflop": gflop_per_step(shape, args.envs), "train": {}}
    steps = args.steps * SHAPES[shape][2] // 10 if shape == "paper" else args.steps
    print(f"\n[{shape} shapes] f_img {SHAPES[shape][0]}x{SHAPES[shape][1]}x{SHAPES[shape][1]}, rollout {SHAPES[shape][2]}, "
          f"{args.envs} envs/worker, {res['gflop']:.4f} GFLOP per env step (fp32 count)", flush=True)
    for text in args.layouts:
        w, t = _layout(text)
        for bf16 in (False, True) if args.bf16 else (False,):
            name = f"{text} {'bf16' if bf16 else 'fp32'}"
            if text.endswith("run") and device.type == "cpu":
                wall, extra = train_side_by_side(shape, args.envs, steps, bf16, w), ""
            elif w == 1:
                wall, per_cpu = train_one_process(shape, args.envs, steps, bf16, t, device)
                extra = f"({per_cpu:6.0f} per CPU-s)"
            elif device.type == "cpu" and not text.endswith("run"):
                wall, extra = train_hogwild(shape, args.envs, steps, bf16, w, t), ""
            else:
                continue
            roof = w * args.roof[(t, bf16)]
            res["train"][name], res.setdefault("roof_pct", {})[name] = wall, 100 * wall * res["gflop"] / roof
            print(f"  train {name:10s}: {wall:7.0f} env-steps/s {extra}  {wall * res['gflop']:6.1f} GFLOP/s = "
                  f"{res['roof_pct'][name]:4.0f}% of the {roof:.0f} GFLOP/s {'bf16' if bf16 else 'fp32'} roof of {w}x{t} thread(s)", flush=True)
    for t in sorted({_layout(x)[1] * _layout(x)[0] for x in args.layouts}):
        for bf16 in (False, True) if args.bf16 else (False,):
            name = f"{t} thread(s) {'bf16' if bf16 else 'fp32'}"
            wall, per_cpu, rows = eval_speed(shape, 64, args.eval_episodes, t, device, bf16)
            res.setdefault("eval", {})[name] = wall
            print(f"  eval  {name}, batch 64: {wall:7.0f} env-steps/s ({per_cpu:6.0f} per CPU-s; "
                  f"{rows:4.1f} active rows per forward on average)", flush=True)
    return res


def summary(results: dict) -> None:
    """The acceptance figures one checkout gives alone (``--ab`` adds the ratios against another)."""
    print("\nacceptance figures of this checkout alone      measured   target")
    for shape in ("demo", "paper"):
        if shape not in results:
            continue
        tr, pct = results[shape]["train"], results[shape]["roof_pct"]
        if "1x1 fp32" in tr:
            print(f"  {shape:5s} 1x1 fp32 share of the fp32 roof       {pct['1x1 fp32']:5.0f}%   >= {ACCEPT[shape]['roof']:g}%")
            for k in ("1x2 fp32", "2x1 fp32", "2run fp32"):
                if k in tr:
                    print(f"  {shape:5s} {k} / 1x1 fp32                 {tr[k] / tr['1x1 fp32']:5.2f}x" + (f"   >= {ACCEPT['2run']:g}x" if k == "2run fp32" else ""))
    print("  (the speed-ups over another checkout and the evaluation comparison: --ab TREE)")


#: Acceptance of the rollout-recomputing learner (1x1 against TREE, share of the roof, 2run / 1x1).
ACCEPT = {"demo": {"ratio": 1.8, "roof": 70.0}, "paper": {"ratio": 1.3, "roof": 80.0}, "2run": 1.8, "eval": 1.0}
#: Training steps per A/B measurement (paper shapes: x3, the longer rollout).
AB_STEPS = 3200


def measure_one(kind: str, shape: str, steps: int, episodes: int, envs: int) -> dict:
    """One A/B figure in this process (``--measure``): the roof probe, then ``kind`` = ``1x1`` |
    ``2run`` (training) or ``eval`` (batch 64, one thread)."""
    torch.set_num_threads(1)
    roof = matmul_gflops(torch.float32, torch.device("cpu"))
    if kind == "1x1":
        value = train_one_process(shape, envs, steps, False, 1, torch.device("cpu"))[0]
    elif kind == "2run":
        value = train_side_by_side(shape, envs, steps, False, 2)
    else:
        value = eval_speed(shape, 64, episodes, 1, torch.device("cpu"))[0]
    roof_after = matmul_gflops(torch.float32, torch.device("cpu"))
    return {"value": value, "roof": roof, "roof_after": roof_after, "load": os.getloadavg()[0], "matmul": use_matmul()}


def _run_measure(tree: Path, kind: str, shape: str, args) -> dict:
    """:func:`measure_one` in a fresh process whose ``akgvp`` is the one of ``tree``."""
    steps = args.ab_steps * (3 if shape == "paper" else 1)
    cmd = [sys.executable, __file__, "--measure", kind, shape, str(steps), str(args.eval_episodes), str(args.envs)]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def ab(args) -> None:
    """The A/B of ``--ab``: alternate TREE and this checkout per figure, print medians, ratios,
    roof shares and the acceptance."""
    trees = {"old": Path(args.ab).resolve(), "new": Path(__file__).resolve().parents[1]}
    print(f"A/B: old = {trees['old']} ({_commit(trees['old'])}), new = {trees['new']} ({_commit(trees['new'])}); "
          f"{args.repeats} alternating repeat(s) per figure, each in a fresh process", flush=True)
    figures = [(kind, shape) for shape in args.shapes for kind in ("1x1", "2run", "eval")]
    res: dict = {f: {"old": [], "new": []} for f in figures}
    for r in range(args.repeats):
        for f in figures:
            for side in ("old", "new") if r % 2 == 0 else ("new", "old"):
                m = _run_measure(trees[side], *f, args)
                res[f][side].append(m)
                print(f"  [{r + 1}] {f[1]:5s} {f[0]:4s} {side}: {m['value']:7.0f} env-steps/s   roof {m['roof']:.0f} / {m['roof_after']:.0f} "
                      f"GFLOP/s   load {m['load']:.1f}   products: {m.get('matmul', 'torch')}", flush=True)
    gflop = {shape: gflop_per_step(shape, args.envs) for shape in args.shapes}
    ab_table(res, gflop, args)


def _commit(tree: Path) -> str:
    out = subprocess.run(["git", "-C", str(tree), "log", "-1", "--format=%h"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True).stdout
    return out.stdout.strip() + ("+dirty" if dirty.strip() else "")


def _med(ms: list[dict], key: str = "value") -> float:
    return statistics.median(m[key] for m in ms)


def ab_table(res: dict, gflop: dict, args) -> None:
    """Medians, spreads, ratios, roof shares and the acceptance lines."""
    print("\nfigure            old (median, range)        new (median, range)       new/old   new % of roof (its process's probe)")
    for (kind, shape), sides in res.items():
        old, new = sides["old"], sides["new"]
        pct = [100 * m["value"] * gflop[shape] / (m["roof"] * (2 if kind == "2run" else 1)) for m in new]
        share = "" if kind == "eval" else f"{statistics.median(pct):4.0f}% ({min(pct):.0f}-{max(pct):.0f})"
        print(f"  {shape:5s} {kind:4s}   {_med(old):7.0f} ({min(m['value'] for m in old):.0f}-{max(m['value'] for m in old):.0f})"
              f"      {_med(new):7.0f} ({min(m['value'] for m in new):.0f}-{max(m['value'] for m in new):.0f})"
              f"      {_med(new) / _med(old):5.2f}x   {share}")
    print("  GFLOP per env step (one forward, backward, Adam): " + ", ".join(f"{s} {g:.4f}" for s, g in gflop.items()))
    print("\nacceptance                                   measured     target   result")
    for shape in args.shapes:
        one, two, ev = res[("1x1", shape)], res[("2run", shape)], res[("eval", shape)]
        ratio = _med(one["new"]) / _med(one["old"])
        roof = statistics.median(100 * m["value"] * gflop[shape] / m["roof"] for m in one["new"])
        scale = _med(two["new"]) / _med(one["new"])
        ev_ratio = _med(ev["new"]) / _med(ev["old"])
        for name, got, target, unit in ((f"{shape} 1x1 new / old", ratio, ACCEPT[shape]["ratio"], "x"),
                                        (f"{shape} 1x1 share of the fp32 roof", roof, ACCEPT[shape]["roof"], "%"),
                                        (f"{shape} 2run / 1x1 (new)", scale, ACCEPT["2run"], "x"),
                                        (f"{shape} eval batch 64 new / old", ev_ratio, ACCEPT["eval"], "x")):
            print(f"  {name:42s} {got:7.2f}{unit:1s}   >= {target:g}{unit:1s}   {'pass' if got >= target else 'FAIL'}")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--measure":  # one A/B figure, in the process ab() spawned
        kind, shape, steps, episodes, envs = sys.argv[2:7]
        print(json.dumps(measure_one(kind, shape, int(steps), int(episodes), int(envs))))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", nargs="+", choices=tuple(SHAPES), default=list(SHAPES))
    ap.add_argument("--layouts", nargs="+", default=["1x1", "1x2", "2x1", "2run"],
                    help="WORKERSxTHREADS (Hogwild workers on one model), e.g. 1x1 1x2 2x1, or Nrun: N independent 1-thread runs side by side")
    ap.add_argument("--steps", type=int, default=6400,
                    help="training env steps per measurement (paper shapes: x3); 2x1 splits them over its workers, so fewer make its figure noisy")
    ap.add_argument("--envs", type=int, default=DEFAULT_ENVS, help="envs per worker")
    ap.add_argument("--no-bf16", dest="bf16", action="store_false", help="skip the bf16 autocast measurements")
    ap.add_argument("--eval-episodes", type=int, default=1024,
                    help="evaluation episodes (with few, the batch runs mostly part-empty at the end of the list)")
    ap.add_argument("--device", default="cpu", help="auto | cpu | cuda[:N] (2-worker layouts: CPU only)")
    ap.add_argument("--compete", action="store_true", help="run a competing CPU-bound process during the measurements")
    ap.add_argument("--ab", metavar="TREE", help="A/B against the akgvp package of the checkout TREE (module docstring)")
    ap.add_argument("--repeats", type=int, default=2, help="--ab: alternating repeats of each figure")
    ap.add_argument("--ab-steps", type=int, default=AB_STEPS, help="--ab: training env steps per figure (paper shapes: x3)")
    ap.add_argument("--matmul", choices=("auto", "torch", "onednn"), default="auto",
                    help="which library computes the fp32 products (train.matmul; auto: the faster here, timed at start-up)")
    args = ap.parse_args()
    bad = [x for x in args.layouts if not re.fullmatch(r"[1-9]\d*x[1-9]\d*|[1-9]\d*run", x)]
    if bad:
        ap.error(f"--layouts: expected WORKERSxTHREADS (e.g. 2x1) or Nrun (e.g. 2run), got {bad}")
    if args.ab is not None and not (Path(args.ab) / "akgvp" / "__init__.py").is_file():
        ap.error(f"--ab: expected a checkout of the code (a folder holding akgvp/__init__.py), got {args.ab!r}")
    device = resolve_device(args.device, "--device")
    os.environ[MATMUL_ENV] = args.matmul
    print(f"CPU {cpu_model()}; uptime: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}; "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, {os.cpu_count()} cores, device {device}, "
          f"load avg {os.getloadavg()[0]:.1f}" + (torch.cuda.get_device_name(device) if device.type == "cuda" else ""))
    if kernels is not None:
        torch.set_num_threads(1)
        probe = ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in kernels.probe().items())
        print(f"fp32 products (--matmul {args.matmul}): {use_matmul()} at 1 thread (the start-up probe: {probe}); "
              f"roof by library, 1 thread: " + ", ".join(f"{lib} {_product_gflops(torch.float32, torch.device('cpu'), 1024, 10, lib):.0f}"
                                                         for lib in _libraries(torch.float32, torch.device("cpu"))) + " GFLOP/s; 16 x 2048 @ 2048 x 2048: "
              + ", ".join(f"{lib} {_product_gflops(torch.float32, torch.device('cpu'), 2048, 50, lib, rows=16):.0f}"
                          for lib in _libraries(torch.float32, torch.device("cpu"))) + " GFLOP/s")
    if args.ab is not None:
        comp = competitor() if args.compete else None
        try:
            ab(args)
        finally:
            if comp is not None:
                comp.kill()
        print(f"uptime at the end: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
        return
    args.roof = {}
    for t in sorted({_layout(x)[1] for x in args.layouts}):
        torch.set_num_threads(t)
        args.roof[(t, False)] = matmul_gflops(torch.float32, device)
        args.roof[(t, True)] = matmul_gflops(torch.bfloat16, device, reps=4)
        print(f"matmul roof, {t} thread(s): fp32 {args.roof[(t, False)]:.0f} GFLOP/s, bf16 {args.roof[(t, True)]:.0f} GFLOP/s")
    comp = competitor() if args.compete else None
    try:
        results = {shape: measure_shape(shape, args, device) for shape in args.shapes}
    finally:
        if comp is not None:
            comp.kill()
    summary(results)
    print(f"uptime at the end: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}" + (" (with the competing process)" if comp else ""))


if __name__ == "__main__":
    main()
