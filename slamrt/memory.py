"""The process's memory policy: freed large arrays go back to the system (glibc's ``malloc``).

glibc serves a block of at least its *mmap threshold* with a mapping of its own, unmapped when
the block is freed, and smaller blocks from its heap, whose freed pages mostly stay resident.
The threshold starts at 128 KiB but rises to the size of the largest mapped block freed so far
(up to 32 MiB): once a run has freed its first multi-megabyte likelihood grid, every array up
to that size comes from the heap, and the heap keeps what the grids and searches free.
:func:`fix_mmap_threshold` sets the threshold once (:data:`MMAP_THRESHOLD`), which also stops
it from rising. Measured on freiburg-campus (peak RSS, ``/usr/bin/time``): 612 MB with the
rising threshold, 458 MB at 4 MiB (8 s of system time, as with the rising threshold), 426 MB
at 128 KiB; the system time fresh mappings cost (Intel: 0.5 s rising, 0.7 s at 4 MiB, 1.0 s
at 1 MiB, 1.6 s at 128 KiB) sets the choice. A
threshold given in the environment (``MALLOC_MMAP_THRESHOLD_``) is left as it is; elsewhere
than glibc nothing is done.
"""

from __future__ import annotations

import ctypes
import os
import sys

#: ``mallopt`` parameter number of the mmap threshold (glibc's ``M_MMAP_THRESHOLD``).
M_MMAP_THRESHOLD = -3

#: The threshold kept: blocks from 4 MiB on (grids, their temporaries) are mapped.
MMAP_THRESHOLD = 4 << 20

_ENV = "MALLOC_MMAP_THRESHOLD_"


def fix_mmap_threshold(threshold: int = MMAP_THRESHOLD) -> bool:
    """Fix glibc's mmap threshold at ``threshold`` bytes; whether it was set.

    False where it cannot be (not Linux, no ``mallopt``, refused) or where the environment sets
    it already.
    """
    if not sys.platform.startswith("linux") or _ENV in os.environ:
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, int(threshold)))
