"""glibc allocator settings for the planner's many large, short-lived tensors.

By default glibc serves every allocation above 128 KiB (a threshold that adapts upwards only
after such blocks are freed) with its own ``mmap`` and returns it to the kernel on ``free``,
so each flow step's temporaries fault their pages in anew. Keeping freed memory in the heap
spares those page faults and makes ``policy.plan`` faster (``icgrasp [--default-allocator]
bench plan`` compares the two; docs/how_it_works.md). The price: the process keeps its peak
heap instead of shrinking after a plan.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

M_TRIM_THRESHOLD = -1  # mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
KEEP_BELOW = 1 << 30  # bytes: blocks under 1 GiB come from the heap and stay there when freed

_log = logging.getLogger(__name__)


def keep_freed_memory(limit: int = KEEP_BELOW) -> bool:
    """Serve blocks under ``limit`` bytes from the heap and never trim it (glibc ``mallopt``).
    Returns False, changing nothing, where the C library is not glibc."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        _log.debug("no glibc mallopt here; allocator left as it is")
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, limit)) and bool(mallopt(M_TRIM_THRESHOLD, limit))
