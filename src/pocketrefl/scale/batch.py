"""Many captures in one go: each reconstructed into its own folder, those already done skipped."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._shared.errors import InputError, PocketreflError
from .._shared.progress import console

__all__ = ["BatchItem", "batch_reconstruct", "capture_name"]


@dataclass(frozen=True)
class BatchItem:
    """One capture of a batch: where its SVBRDF goes and what happened (done/skipped/failed)."""

    capture: Path
    out: Path
    status: str
    message: str = ""


def capture_name(capture: str | os.PathLike[str]) -> str:
    """The output folder name of a capture: its folder's name (of ``capture.json``'s folder)."""
    p = Path(capture)
    return (p.parent if p.suffix == ".json" else p).resolve().name


def batch_reconstruct(
    captures: Iterable[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    *,
    progress: bool = True,
    reconstruct: Callable[..., Any] | None = None,
    **options: Any,
) -> list[BatchItem]:
    """Reconstruct every capture into ``out_dir/<capture name>``, skipping finished ones.

    A capture counts as done when its folder holds ``svbrdf.json`` (SVBRDF folders are written
    atomically, so a present one is complete). An unfinished tiled run resumes (``options`` as
    :func:`pocketrefl.pipeline.reconstruct`'s, ``resume`` included). A capture that fails with
    a :class:`~pocketrefl.PocketreflError` is reported and the batch goes on; the batch raises
    an :class:`InputError` naming the failed ones at the end.
    """
    if reconstruct is None:
        from ..pipeline import reconstruct
    caps = [Path(c) for c in captures]
    names = [capture_name(c) for c in caps]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(
            "two captures would write the same output folder",
            value=dup,
            hint="Give captures whose folders have distinct names",
        )
    out_dir = Path(out_dir)
    items = []
    for i, (cap, name) in enumerate(zip(caps, names, strict=True)):
        out = out_dir / name
        head = f"[{i + 1}/{len(caps)}] {name}"
        if (out / "svbrdf.json").is_file():
            items.append(BatchItem(cap, out, "skipped", "already done"))
            if progress:
                console.print(f"{head}: already done, skipped")
            continue
        if progress:
            console.print(f"{head}: reconstructing into [bold]{out}[/]")
        try:
            reconstruct(cap, out, progress=progress, **options)
        except PocketreflError as e:
            items.append(BatchItem(cap, out, "failed", str(e)))
            console.print(f"{head}: [bold red]failed[/]: {e}")
            continue
        items.append(BatchItem(cap, out, "done"))
    failed = [it for it in items if it.status == "failed"]
    if failed:
        raise InputError(
            f"{len(failed)} of {len(items)} captures failed",
            value=[str(it.capture) for it in failed],
            hint="See the messages above; the others were written or skipped",
        )
    return items
