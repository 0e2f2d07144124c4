"""Keep freed memory inside the process (glibc malloc), so a training update does not page-fault.

glibc serves an allocation above its mmap threshold (128 KiB at start, raised by the sizes it
has seen freed) with a fresh ``mmap`` and gives it back on ``free``; trimming returns the top of
the heap to the OS too. Every update of a navigator allocates the same few MB-sized temporaries
(weight gradients, the rollout's activations), so each update faulted in its memory page by page
again: thousands of minor faults per demo-shape update (``AKGVP_MALLOC=default
benchmarks/train_speed.py`` beside the default shows what that costs on the machine at hand).

:func:`keep_freed_memory` raises the mmap threshold to glibc's maximum (32 MiB on 64-bit) and
switches trimming off, so freed blocks are reused instead. The cost is that the process keeps
its peak heap until it exits. Not glibc (macOS, musl): nothing to do. ``AKGVP_MALLOC=default``,
or glibc's own ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` in the environment, keep
the user's choice.
"""

from __future__ import annotations

import ctypes
import os
import platform

#: ``mallopt`` parameters (glibc ``malloc.h``).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: glibc's largest mmap threshold on 64-bit (``DEFAULT_MMAP_THRESHOLD_MAX``), and "never trim".
MMAP_THRESHOLD_MAX = 4 * 1024 * 1024 * ctypes.sizeof(ctypes.c_long)
NEVER_TRIM = 2**31 - 1


def keep_freed_memory() -> bool:
    """Apply the settings above where glibc is the allocator; returns whether it did."""
    if os.environ.get("AKGVP_MALLOC", "keep") == "default" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    done = False
    for option, value, env in ((M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX, "MALLOC_MMAP_THRESHOLD_"),
                               (M_TRIM_THRESHOLD, NEVER_TRIM, "MALLOC_TRIM_THRESHOLD_")):
        if env not in os.environ:
            done = mallopt(option, value) == 1 or done
    return done
