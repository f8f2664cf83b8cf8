"""Helpers shared by the command-line commands of every stage."""

from __future__ import annotations

import functools
import sys

import click
from rich.markup import escape

from .errors import PocketreflError
from .progress import console

__all__ = ["clipped_option", "device_option", "friendly", "neighbourhoods_option"]


def friendly(fn):
    """Turn a PocketreflError into a one-line message and a non-zero exit, no traceback.

    Wrap every click command with it (below the click decorators)::

        @click.command()
        @friendly
        def export(...): ...
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except PocketreflError as e:
            console.print(f"[bold red]error:[/] {escape(str(e))}", soft_wrap=True)
            sys.exit(e.exit_code)
        except KeyboardInterrupt:
            console.print(
                "[bold red]interrupted[/]: no partial output was left behind (a tiled "
                "reconstruction keeps its finished tiles: run the same command to resume)"
            )
            sys.exit(130)

    return wrapper


def _two_modes(flag: str, modes: tuple[str, str], default: str, help: str):
    """A ``--flag a|b`` option with ``default`` first in the choices (the commands differ in
    which mode they default to)."""
    other = modes[1] if default == modes[0] else modes[0]
    return click.option(
        flag, type=click.Choice([default, other]), default=default, show_default=True, help=help
    )


def clipped_option(default: str):
    """The ``--clipped drop|bound`` option of the commands that reconstruct (``default`` first
    in the choices): :func:`pocketrefl.pipeline.reconstruct`'s ``clipped``."""
    return _two_modes(
        "--clipped",
        ("drop", "bound"),
        default,
        "'drop': clipped samples are left out of the fit (the paper); 'bound': their "
        "recorded values are lower bounds on the fit (better on clipped highlights).",
    )


def neighbourhoods_option(default: str):
    """The ``--neighbourhoods drawn|cover`` option of the commands that reconstruct
    (``default`` first in the choices): :func:`pocketrefl.pipeline.reconstruct`'s
    ``neighbourhoods``."""
    return _two_modes(
        "--neighbourhoods",
        ("drawn", "cover"),
        default,
        "'drawn': the candidate neighbourhoods of random convex combinations of the "
        "references (the paper); 'cover': also each reference's own k nearest, so every "
        "reference can be used (random combinations never reach the sharpest lobes).",
    )


def exposure_option(fn):
    """The ``--exposure-ev`` option of the commands that simulate a capture:
    :class:`pocketrefl.simulate.Sensor`'s ``exposure_compensation``."""
    return click.option(
        "--exposure-ev",
        type=float,
        default=0.0,
        show_default=True,
        help="Exposure compensation of the simulated camera's auto-exposure, stops (the "
        "capture guide's for polished metals: -1, which keeps their highlights measured).",
    )(fn)


def device_option(fn):
    """The ``--device cpu|gpu|auto`` option of the commands that reconstruct:
    :func:`pocketrefl.pipeline.reconstruct`'s ``device``."""
    from .gpu import DEVICES

    return click.option(
        "--device",
        type=click.Choice(list(DEVICES)),
        default="cpu",
        show_default=True,
        help="Where the DTW and NNLS of the target run: 'gpu' needs pocketrefl[gpu] and an "
        "NVIDIA GPU (full DTW search of every texel, the CPU's kernels compiled for CUDA); "
        "'auto' uses a GPU when one is usable.",
    )(fn)
