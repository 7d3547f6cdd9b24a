"""The C allocator's settings for training: keep freed tensor memory instead of giving it back.

Every minibatch of an update allocates and frees the same activations of a few MB each. glibc by
default serves large blocks with mmap and returns memory freed at the top of its heap to the
system, so each minibatch faults the same pages in again: a best-recipe training process had
three times the page faults it has with the memory kept, and its updates took about 15 % longer. The
numbers do not change: torch aligns every tensor to 64 bytes wherever its memory comes from
(tests/test_training.py checks the runs are identical either way).
"""
from __future__ import annotations

import ctypes
import functools
import sys

# mallopt's parameters (glibc's malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# the largest mmap threshold glibc accepts on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX): blocks below it
# come from the heap; a training process's activations are well below it
_MMAP_THRESHOLD = 32 << 20
# free memory at the heap's top is given back only beyond this: a training process's working set
# (a few hundred MB) stays mapped
_TRIM_THRESHOLD = 1 << 30


@functools.cache  # process-wide: set once
def keep_freed_memory() -> bool:
    """Set the process's allocator to keep freed memory (glibc only); True if it was set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
    except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
