"""Frame sources: the images of a capture, streamed one frame at a time.

:func:`open_frames` returns a :class:`FrameSource` for a :class:`~pocketrefl.capture.spec.Capture`:

* ``frames`` with a printf pattern (``frames/%05d.png``): the numbered files, starting at the
  lowest number present, with no gap allowed; frame index 0 is the first file;
* ``frames`` with a glob (``frames/*.png``): the matching files in natural order (numbers inside
  names compare as numbers);
* ``video``: decoded with PyAV (FFmpeg), any container and codec it reads (MP4/MOV, H.264,
  HEVC, ...). 8-bit video gives uint8 frames (rgb24, ``max_code`` 255); 9- to 16-bit video
  (e.g. ``yuv420p10le``) gives uint16 frames of its own code values (``gbrp10le``: 0 … 1023
  for 10 bits, so ``max_code`` is 1023 and the default saturation level 1022). The display
  rotation (the stream's display-matrix side data, or a legacy ``rotate`` tag) is applied, so
  frames come upright as a player shows them. Frames are numbered in the order the decoder
  gives them, whatever their timestamps (variable frame rate is fine), and counted by demuxing
  the whole file (a header's frame count is not trusted; one promising more frames than the
  file holds means it was truncated: an error).

Iterating yields ``(index, rgb)`` with ``rgb`` an ``(H, W, 3)`` uint8 or uint16 array of *code
values* (sRGB or whatever the camera wrote; not linear). Only one frame is held at a time.

:meth:`FrameSource.map` applies a function to every frame in a small pool of threads (image
files are decoded in the workers, which cv2 does without the GIL; a video is decoded in the
calling thread, streaming) and yields the results in frame order; a few frames are in flight
at a time.
"""

from __future__ import annotations

import functools
import glob as _glob
import os
import re
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .png import png_header, read_png_rows

__all__ = ["FrameSource", "ImageFrames", "VideoFrames", "open_frames", "read_image"]

_PRINTF = re.compile(r"%(0?)(\d*)d")
_R = TypeVar("_R")

MAX_WORKERS = 8
"""Upper bound of the default worker count of :meth:`FrameSource.map`."""


def default_workers() -> int:
    """Worker threads of :meth:`FrameSource.map` by default: the usable CPUs, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_WORKERS))


def ordered_map(
    tasks: Iterable[tuple[int, Callable[[], _R]]], workers: int, depth: int
) -> Iterator[tuple[int, _R]]:
    """Run ``(key, task)`` pairs in ``workers`` threads, at most ``depth`` at a time; yield
    ``(key, task())`` in the order of ``tasks``. An exception comes out where its task's result
    would have (earlier results are yielded first); on exit the tasks not started are dropped.
    ``workers <= 1`` runs every task in the calling thread."""
    if workers <= 1:
        for key, task in tasks:
            yield key, task()
        return
    depth = max(int(depth), 1)
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="pocketrefl-frames")
    pending: deque[tuple[int, Future[_R]]] = deque()
    try:
        for key, task in tasks:
            pending.append((key, pool.submit(task)))
            if len(pending) >= depth:
                k, f = pending.popleft()
                yield k, f.result()
        while pending:
            k, f = pending.popleft()
            yield k, f.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _natural_key(s: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def read_image(
    path: str | Path, *, field: str | None = None
) -> NDArray[np.uint8] | NDArray[np.uint16]:
    """Read one 8- or 16-bit image file as ``(H, W, 3)`` RGB code values.

    Grey images are repeated over the three channels; an alpha channel is dropped. Raises
    :class:`InputError` (naming the file) for a missing, unreadable or unsupported image.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"frame file not found: {path}", file=path, field=field)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(
            "cannot read the image (corrupt, truncated or an unsupported format)",
            file=path,
            field=field,
            hint="Frames must be 8- or 16-bit PNG, JPEG or TIFF files",
        )
    if img.dtype not in (np.uint8, np.uint16):
        raise InputError(
            f"unsupported pixel type {img.dtype}",
            file=path,
            field=field,
            hint="Frames must be 8- or 16-bit integer images",
        )
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    else:
        raise InputError(f"unsupported image layout {img.shape}", file=path, field=field)
    return np.ascontiguousarray(img)


class FrameSource:
    """The frames of a capture, read lazily.

    Attributes
    ----------
    path
        The video file or the frame pattern (for messages).
    shape
        ``(H, W, 3)`` of every frame.
    dtype
        ``uint8`` or ``uint16``.
    max_code
        255 or 65535: the largest code value.
    """

    path: str
    shape: tuple[int, int, int]
    dtype: np.dtype[Any]

    @property
    def max_code(self) -> int:
        return int(np.iinfo(self.dtype).max)

    def __len__(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def frames(
        self, indices: Iterable[int] | None = None
    ) -> Iterator[tuple[int, NDArray[Any]]]:  # pragma: no cover - abstract
        """Yield ``(index, rgb)`` in increasing index order, for ``indices`` (default: all)."""
        raise NotImplementedError

    def __iter__(self) -> Iterator[tuple[int, NDArray[Any]]]:
        return self.frames()

    def map(
        self,
        fn: Callable[[int, NDArray[Any]], _R],
        indices: Iterable[int] | None = None,
        *,
        workers: int | None = None,
        depth: int | None = None,
        rows: int | None = None,
    ) -> Iterator[tuple[int, _R]]:
        """Yield ``(index, fn(index, rgb))`` in increasing index order, for ``indices`` (default:
        all), with ``fn`` running in ``workers`` threads (default :func:`default_workers`).

        At most ``depth`` frames (default ``2 * workers``) are decoded or processed ahead of
        the one yielded, so memory stays bounded. ``fn`` must be thread-safe; it should release
        the GIL for its heavy parts (cv2, numpy, nogil numba kernels). Errors of a frame (and of
        ``fn``) are raised in frame order, after the results of the frames before it.

        ``rows``: ``fn`` needs only the first ``rows`` rows of each frame, and may get frames
        cut to them (PNG frames are then decoded only that far, :mod:`.png`; other sources
        give whole frames).
        """
        w = default_workers() if workers is None else max(1, int(workers))
        d = 2 * w if depth is None else max(1, int(depth))
        return ordered_map(self._tasks(fn, indices, rows), w, d)

    def _tasks(
        self,
        fn: Callable[[int, NDArray[Any]], _R],
        indices: Iterable[int] | None,
        rows: int | None = None,
    ) -> Iterator[tuple[int, Callable[[], _R]]]:
        # Default: decode in the calling thread (a video streams), process in the workers.
        for i, img in self.frames(indices):
            yield i, functools.partial(fn, i, img)

    def read(self, index: int) -> NDArray[Any]:
        """One frame (for a video this decodes up to it)."""
        for _, img in self.frames([index]):
            return img
        raise InputError(f"no frame {index}", file=self.path)  # pragma: no cover

    def _wanted(self, indices: Iterable[int] | None) -> set[int] | None:
        if indices is None:
            return None
        w = {int(i) for i in indices}
        bad = [i for i in w if not 0 <= i < len(self)]
        if bad:
            raise InputError(
                f"frame index out of range (the source has {len(self)} frames)",
                file=self.path,
                value=min(bad),
            )
        return w


class ImageFrames(FrameSource):
    """Frames stored as numbered or globbed image files."""

    def __init__(self, files: list[Path], pattern: str) -> None:
        if not files:
            raise InputError("no frame files", file=pattern)
        self.files = files
        self.path = pattern
        first = read_image(files[0], field="frames[0]")
        self.shape = (int(first.shape[0]), int(first.shape[1]), 3)
        self.dtype = first.dtype

    def __len__(self) -> int:
        return len(self.files)

    def frames(self, indices: Iterable[int] | None = None) -> Iterator[tuple[int, NDArray[Any]]]:
        for i in self._order(indices):
            yield i, self._read(i)

    def _order(self, indices: Iterable[int] | None) -> Iterable[int]:
        wanted = self._wanted(indices)
        return range(len(self.files)) if wanted is None else sorted(wanted)

    def _read(self, i: int) -> NDArray[Any]:
        """Frame ``i``, checked against the first frame's size and bit depth."""
        img = read_image(self.files[i], field=f"frames[{i}]")
        if img.shape != self.shape:
            raise InputError(
                f"frame size {img.shape[1]} x {img.shape[0]} differs from the first frame's "
                f"{self.shape[1]} x {self.shape[0]} ({self.files[0]})",
                file=self.files[i],
                field=f"frames[{i}]",
                value=[img.shape[1], img.shape[0]],
                hint="All frames must have the same size",
            )
        if img.dtype != self.dtype:
            raise InputError(
                f"frame bit depth ({img.dtype}) differs from the first frame's "
                f"({self.dtype}, {self.files[0]})",
                file=self.files[i],
                field=f"frames[{i}]",
                value=str(img.dtype),
                hint="All frames must have the same bit depth",
            )
        return img

    def _read_rows(self, i: int, rows: int) -> NDArray[Any]:
        """The first ``rows`` rows of frame ``i``: only those decoded when it is a plain PNG of
        the first frame's size and depth, else the whole frame read (and checked) and cut."""
        if rows < self.shape[0]:
            try:
                data = self.files[i].read_bytes()
            except OSError:
                data = b""
            head = png_header(data)
            if head is not None and head[:2] == (self.shape[1], self.shape[0]):
                img = read_png_rows(data, rows)
                if img is not None and img.dtype == self.dtype:
                    return img
        return self._read(i)[:rows]

    def _tasks(
        self,
        fn: Callable[[int, NDArray[Any]], _R],
        indices: Iterable[int] | None,
        rows: int | None = None,
    ) -> Iterator[tuple[int, Callable[[], _R]]]:
        # Decoding happens in the worker, next to ``fn``: cv2.imread releases the GIL, and so
        # do zlib and the unfilter kernel of the row-limited PNG path.
        read = self._read if rows is None else functools.partial(self._read_rows, rows=int(rows))
        for i in self._order(indices):
            yield i, functools.partial(_read_then, read, fn, i)


def _read_then(
    read: Callable[[int], NDArray[Any]], fn: Callable[[int, NDArray[Any]], _R], i: int
) -> _R:
    return fn(i, read(i))


def _printf_files(pattern: str) -> list[Path]:
    m = _PRINTF.search(pattern)
    assert m is not None
    head, tail = pattern[: m.start()], pattern[m.end() :]
    found = _glob.glob(_glob.escape(head) + "*" + _glob.escape(tail))
    rx = re.compile(re.escape(head) + r"(\d+)" + re.escape(tail) + r"\Z")
    nums = []
    for f in found:
        mm = rx.match(f)
        if mm and pattern % int(mm.group(1)) == f:
            nums.append(int(mm.group(1)))
    if not nums:
        raise InputError(
            "no frame file matches the pattern", file=pattern, hint=f"e.g. {pattern % 0}"
        )
    nums.sort()
    start, stop = nums[0], nums[-1]
    if len(nums) != stop - start + 1:
        have = set(nums)
        gap = next(n for n in range(start, stop + 1) if n not in have)
        raise InputError(
            f"frame file missing: {pattern % gap} (frames {start} … {stop} are expected "
            f"without gaps)",
            file=pattern % gap,
            field="frames",
            value=pattern % gap,
        )
    return [Path(pattern % n) for n in range(start, stop + 1)]


class VideoFrames(FrameSource):
    """Frames decoded from a video file with PyAV, upright, in decoding order.

    Attributes
    ----------
    bits
        Bits per component of the decoded stream (8, 10, 12, ...).
    rotation
        Clockwise rotation in degrees (0, 90, 180 or 270) applied to every decoded frame to
        show it upright (the display matrix; formats written by phones carry it).
    """

    def __init__(self, path: str | Path) -> None:
        import av

        self.path = str(path)
        self._av = av
        try:
            with av.open(self.path) as c:
                if not c.streams.video:
                    raise InputError("the file has no video stream", file=self.path)
                s = c.streams.video[0]
                first = next(iter(c.decode(s)), None)
                legacy = s.metadata.get("rotate")
                promised = int(s.frames or 0)
            with av.open(self.path) as c:  # count by demuxing: headers may lie (VFR, edits)
                s = c.streams.video[0]
                n = sum(1 for p in c.demux(s) if p.size)
        except InputError:
            raise
        except (av.FFmpegError, OSError, ValueError) as e:
            raise InputError(
                f"cannot open the video: {e}",
                file=self.path,
                hint="Give a video FFmpeg can decode (e.g. H.264 or HEVC in MP4/MOV)",
            ) from None
        if first is None or n <= 0:
            raise InputError(
                "the video has no decodable frame",
                file=self.path,
                hint="The file may be truncated or empty; re-export it",
            )
        if promised > n:  # the index lists frames the file no longer holds
            raise InputError(
                f"the video stops early: {n} frames decoded, {promised} expected",
                file=self.path,
                hint="The file may be truncated; re-export it",
            )
        fmt = first.format
        self.bits = max((comp.bits for comp in fmt.components), default=8)
        self.rotation = _display_rotation(first, legacy)
        h, w = int(first.height), int(first.width)
        if self.rotation in (90, 270):
            h, w = w, h
        self.shape = (h, w, 3)
        self._n = n
        self._format = "gbrp16le" if self.bits > 10 else ("gbrp10le" if self.bits > 8 else "rgb24")
        self.dtype = np.dtype(np.uint16 if self.bits > 8 else np.uint8)

    @property
    def max_code(self) -> int:
        """The top code value: ``2**bits - 1`` for 9 or 10 bits (their own codes), else the
        dtype's maximum (8 bits: 255; more than 10 bits are scaled to 16: 65535)."""
        if 8 < self.bits <= 10:
            return (1 << self.bits) - 1
        return int(np.iinfo(self.dtype).max)

    def __len__(self) -> int:
        return self._n

    def _upright(self, frame: Any) -> NDArray[Any]:
        img = frame.to_ndarray(format=self._format)
        if self._format == "gbrp10le" and self.bits < 10:
            img = img >> (10 - self.bits)
        if self.rotation:
            img = np.rot90(img, k=-self.rotation // 90)
        return np.ascontiguousarray(img, dtype=self.dtype)

    def frames(self, indices: Iterable[int] | None = None) -> Iterator[tuple[int, NDArray[Any]]]:
        av = self._av
        wanted = self._wanted(indices)
        last = len(self) - 1 if wanted is None else (max(wanted) if wanted else -1)
        if last < 0:
            return
        i = -1
        try:
            with av.open(self.path) as c:
                s = c.streams.video[0]
                s.thread_type = "AUTO"
                for frame in c.decode(s):
                    i += 1
                    if i > last:
                        break
                    if wanted is not None and i not in wanted:
                        continue
                    img = self._upright(frame)
                    if img.shape != self.shape:
                        raise InputError(
                            f"video frame {i} is {img.shape[1]} x {img.shape[0]}, the first "
                            f"frame {self.shape[1]} x {self.shape[0]}",
                            file=self.path,
                            hint="The frame size must not change during the capture",
                        )
                    yield i, img
        except InputError:
            raise
        except (av.FFmpegError, OSError, ValueError) as e:
            raise InputError(
                f"cannot decode the video after frame {i}: {e}",
                file=self.path,
                hint="The file may be damaged; re-export it",
            ) from None
        if i < last:
            raise InputError(
                f"the video stops early: {i + 1} frames decoded, {len(self)} expected",
                file=self.path,
                hint="The file may be truncated; re-export it",
            )


def _display_rotation(frame: Any, legacy: str | None) -> int:
    """Clockwise degrees (0, 90, 180, 270) that show ``frame`` upright.

    FFmpeg's display matrix angle (PyAV ``VideoFrame.rotation``) is counter-clockwise, so the
    frame is turned clockwise by its negative; a legacy ``rotate`` stream tag is clockwise.
    """
    ccw = float(getattr(frame, "rotation", 0) or 0)
    cw = -ccw if ccw else 0.0
    if not cw and legacy:
        try:
            cw = float(legacy)
        except ValueError:
            cw = 0.0
    return int(round(cw / 90.0)) % 4 * 90


def open_frames(capture: Any) -> FrameSource:
    """The :class:`FrameSource` of a :class:`~pocketrefl.capture.spec.Capture`.

    Parameters
    ----------
    capture
        A loaded capture (its ``video`` or ``frames`` field is used).

    Returns
    -------
    A frame source: ``len()``, ``shape`` (H, W, 3), ``dtype``, ``max_code`` (255, 1023, 65535),
    and iteration yielding ``(index, rgb)`` code-value arrays one at a time.
    """
    if capture.video is not None:
        return VideoFrames(capture.video)
    pattern = str(capture.frames)
    if _PRINTF.search(pattern):
        files = _printf_files(pattern)
    else:
        files = [Path(f) for f in sorted(_glob.glob(pattern), key=_natural_key)]
        files = [f for f in files if f.is_file()]
        if not files:
            raise InputError("no frame file matches the glob", file=pattern)
    return ImageFrames(files, pattern)
