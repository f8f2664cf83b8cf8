"""A self-contained HTML report of a reconstruction (``pocketrefl report``)."""

from .diagnostics import read_diagnostics, write_diagnostics
from .page import SECTIONS, build_report, write_report

__all__ = ["SECTIONS", "build_report", "read_diagnostics", "write_diagnostics", "write_report"]
