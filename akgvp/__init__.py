"""akgvp: a reproducibility harness for AKGVP (Xu et al., ICRA 2024).

The package mirrors the paper's pipeline; imports flow one way::

    scenes -> envs -> encoders -> graph -> policy -> rl -> harness     (viz beside)
"""

import os as _os

__version__ = "0.1.0"

#: libgomp (torch's OpenMP runtime on Linux) lets a thread that finished its share of a parallel
#: region spin for the next one ("active" waiting). On a shared 2-core machine the spinning thread
#: holds the core that the other thread, another worker or another user needs, and a 2-thread
#: evaluation or 1x2 training run collapses under load (``benchmarks/train_speed.py --compete``
#: prints it). ``PASSIVE`` makes waiting threads sleep. libgomp reads the variable when it is
#: loaded, so this must run before ``import torch`` (every ``akgvp`` entry point imports this
#: package first; spawned workers inherit the environment); an explicit setting wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .allocator import keep_freed_memory as _keep_freed_memory  # noqa: E402

#: Reuse freed memory instead of page-faulting it in again every update (:mod:`akgvp.allocator`).
MALLOC_TUNED: bool = _keep_freed_memory()
