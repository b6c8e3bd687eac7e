"""The HTML report of the reproductions and the figure helpers the studies share.

:func:`build_report` turns the ``summary.json`` files that ``servoshape
reproduce`` writes into one self-contained page; :mod:`.figures` gives every
study the same plot style and atomic PNG output.  matplotlib is imported only
inside the figure functions.
"""

from __future__ import annotations

from .figures import COLORS, RC_PARAMS, new_figure, save_figure, style
from .html import build_report, load_summaries, render_report

__all__ = [
    "COLORS",
    "RC_PARAMS",
    "build_report",
    "load_summaries",
    "new_figure",
    "render_report",
    "save_figure",
    "style",
]
