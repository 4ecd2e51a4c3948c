"""Keep the memory a frame frees for the next frame (glibc's malloc).

Every live frame allocates and frees the same few arrays of 100-300 KB (the window's
Jacobians and normal equations). By default glibc serves blocks that large with fresh
mappings, or gives the top of its heap back to the system once more than a few hundred KB
lie free there, so each frame faults the same pages in again: four 320 KB arrays a frame
cost 281 page faults a frame (`tests/test_heap.py`), and the live solver's prior normal
equations at a window of 4 took 0.73 ms instead of 0.33 ms (BENCHMARKS.md, issue 4, "Speed
and memory").

`keep_freed_memory` raises both thresholds once for the process, so the freed blocks stay
in the heap and are reused. The resident set then stays at its high-water mark instead of
shrinking after a large transient; the live loop's is flat anyway (BENCHMARKS.md).
"""

from __future__ import annotations

import ctypes
import ctypes.util

#: `mallopt` parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Blocks smaller than this come from the heap, not from fresh mappings (glibc's ceiling on
#: 64-bit systems is 32 MiB).
MMAP_THRESHOLD_BYTES = 16 << 20
#: Free memory at the heap's top beyond this goes back to the system.
TRIM_THRESHOLD_BYTES = 64 << 20


def keep_freed_memory() -> bool:
    """Raise the C library's mmap and trim thresholds for the whole process; True when it
    took (glibc), False where the C library has no `mallopt` or refuses it (then nothing
    changes)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and \
        bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
