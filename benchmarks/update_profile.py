"""Where one ``Learner.update`` spends its time, by kind of work, at the demo's or the paper's
shapes (``torch.profiler`` with ``record_shapes``, the models of ``benchmarks/train_speed.py``):

    .venv/bin/python benchmarks/update_profile.py demo 10          # shape, profiled updates
    PYTHONPATH=/path/to/other/checkout .venv/bin/python benchmarks/update_profile.py paper 2

``AKGVP_BENCH_MATMUL=torch`` (or ``onednn``; default ``auto``) picks the library of the fp32
products (``train.matmul``). The second form profiles another checkout's learner (e.g. a ``git worktree`` of an older commit)
with this script, for a before / after table. Kinds: matrix products with 16 rows (one rollout
step of 16 envs: the acting forward, the recurrent part of the backward), products batched over
the rollout, the 1x1 convs (mkldnn), the fused Adam, everything else; the wall time per update
and the fp32 roof of the same process beside them.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import akgvp  # noqa: F401  (before torch: sets OMP_WAIT_POLICY before libgomp loads)

# isort: split
import torch
from torch.profiler import ProfilerActivity, profile

from akgvp.rl.a3c import Learner, SharedAdam

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_speed as ts  # noqa: E402

KINDS = ("matmul, 16 rows (per step)", "matmul, batched over the rollout", "1x1 conv (mkldnn), fwd + bwd", "Adam (fused)",
         "other ops (pointwise, copies, indexing, RNG, ...)")


def kind(name: str, shapes: list) -> str:
    """The kind of work of one profiled op (:data:`KINDS`)."""
    if name in ("aten::mm", "aten::addmm"):
        return KINDS[0] if ts.DEFAULT_ENVS in (shapes[1] if name == "aten::addmm" else shapes[0]) else KINDS[1]
    if name == "mkldnn::_linear_pointwise":  # oneDNN's product (akgvp.kernels): rows = the input's first dim
        return KINDS[0] if shapes[0][0] == ts.DEFAULT_ENVS else KINDS[1]
    if "convolution" in name:
        return KINDS[2]
    return KINDS[3] if "adam" in name else KINDS[4]


def main() -> None:
    if len(sys.argv) != 3 or sys.argv[1] not in ts.SHAPES or not sys.argv[2].isdigit():
        print(f"usage: update_profile.py {{{'|'.join(ts.SHAPES)}}} UPDATES", file=sys.stderr)
        sys.exit(2)
    shape, n = sys.argv[1], int(sys.argv[2])
    torch.set_num_threads(1)
    matmul = ts.use_matmul()  # AKGVP_BENCH_MATMUL=torch|onednn|auto (default auto), as train_speed.py --matmul
    world, builder, nav = ts.setup(shape)
    learner = Learner(ts.run_cfg(shape, ts.DEFAULT_ENVS, False), world, builder, nav, nav, SharedAdam(nav.parameters()))
    learner.start_chunk(0)
    for _ in range(3):
        learner.update()
    t = time.perf_counter()
    for _ in range(n):
        learner.update()
    wall = (time.perf_counter() - t) / n * 1e3
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(n):
            learner.update()
    ms = dict.fromkeys(KINDS, 0.0)
    for e in prof.key_averages(group_by_input_shape=True):
        ms[kind(e.key, e.input_shapes)] += e.self_cpu_time_total / n / 1e3
    total, roof = sum(ms.values()), ts.matmul_gflops(torch.float32, torch.device("cpu"))
    print(f"{shape}: {wall:.1f} ms per update wall ({learner.tc.rollout * ts.DEFAULT_ENVS / wall * 1e3:.0f} env-steps/s), "
          f"{total:.1f} ms in profiled ops; fp32 roof {roof:.0f} GFLOP/s; products by {matmul}")
    for k in KINDS:
        print(f"  {ms[k]:7.1f} ms  {100 * ms[k] / total:4.0f}%  {k}")


if __name__ == "__main__":
    main()
