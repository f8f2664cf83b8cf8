"""Memory paging: how fresh arrays get their pages, which costs a run time on some machines.

* :func:`plain_pages`: numpy's huge-page advice off (first writes slow where the kernel
  compacts memory for huge pages synchronously);
* :func:`reuse_freed_memory`: glibc's malloc keeps freed memory for the next arrays instead of
  unmapping it (every fresh large array otherwise faults its pages in again, zero-filled).
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["plain_pages", "reuse_freed_memory"]


class _ProcessSetting:
    """A process-wide setting made by its first user and undone by its last one (nested and
    concurrent uses are counted under a lock)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0
        self._saved: Any = None

    @contextmanager
    def held(self, make: Callable[[], Any], undo: Callable[[Any], Any]) -> Iterator[None]:
        """``make()`` if no one holds it yet; ``undo(what make returned)`` when the last leaves."""
        with self._lock:
            if self._users == 0:
                self._saved = make()
            self._users += 1
        try:
            yield
        finally:
            with self._lock:
                self._users -= 1
                if self._users == 0:
                    undo(self._saved)


_PAGES = _ProcessSetting()
_REUSE = _ProcessSetting()


def _numpy_hugepage_switch():
    """numpy's (private) switch of ``madvise(MADV_HUGEPAGE)`` on its large arrays, or None."""
    for mod in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            fn = getattr(importlib.import_module(mod), "_set_madvise_hugepage", None)
        except ImportError:  # pragma: no cover - numpy 1.x / 2.x spell it differently
            continue
        if fn is not None:
            return fn
    return None  # pragma: no cover


@contextmanager
def plain_pages():
    """Within it, numpy does not ask the kernel for transparent huge pages for new arrays.

    numpy advises ``MADV_HUGEPAGE`` for every array of 4 MiB or more; where transparent huge
    pages are ``madvise``-only with ``defrag=madvise`` (a common default), each first touch of
    such an array may compact memory synchronously. On the 2-core benchmark VM that makes the
    first write of a fresh 708 MB array take ~1.7 s instead of ~0.3 s with ordinary pages, and
    :func:`reconstruct` writes several. Values are unaffected (only how memory is paged).
    Nested and concurrent uses are counted: the previous setting comes back when the last one
    leaves. No-op if numpy lacks the switch.
    """
    switch = _numpy_hugepage_switch()
    if switch is None:  # pragma: no cover
        yield
        return
    with _PAGES.held(lambda: bool(switch(False)), switch):
        yield


# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
#: glibc's defaults, restored when the last user leaves.
_MMAP_MAX_DEFAULT = 65536
_TRIM_THRESHOLD_DEFAULT = 128 * 1024


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    """The C library if it is glibc (``mallopt`` and ``malloc_trim``), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 - raises AttributeError on musl
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        libc.malloc_trim.argtypes = [ctypes.c_size_t]
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return None
    return libc


@contextmanager
def reuse_freed_memory():
    """Within it, memory freed by the process stays with glibc's malloc for the next arrays.

    glibc maps every allocation of more than its mmap threshold (at most 32 MiB) on its own
    and unmaps it when freed, so each large temporary of a tile (samples, calibrated and
    aligned sequences) faults its pages in again, zero-filled by the kernel: ~70,000 page
    faults and ~0.3 s of system time per 129 x 129 x 900 tile on the 2-core development VM.
    Here no allocation is mapped on its own (``M_MMAP_MAX`` = 0) and the heap's free top is
    not returned (``M_TRIM_THRESHOLD`` = 2 GiB): the next tile's arrays reuse the pages. When
    the last (nested or concurrent) user leaves, glibc's defaults come back and
    ``malloc_trim(0)`` returns the free memory to the system. Values are unaffected; no-op
    where the C library is not glibc.
    """
    libc = _glibc()
    if libc is None:  # pragma: no cover
        yield
        return

    def keep() -> None:
        libc.mallopt(_M_MMAP_MAX, 0)
        libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)

    def give_back(_: None) -> None:
        libc.mallopt(_M_MMAP_MAX, _MMAP_MAX_DEFAULT)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_DEFAULT)
        libc.malloc_trim(0)

    with _REUSE.held(keep, give_back):
        yield
