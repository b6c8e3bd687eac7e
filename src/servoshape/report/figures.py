"""Figure helpers shared by the studies: one look for every plot, atomic PNG output.

matplotlib is imported inside the functions (never at module import), and
figures are created as :class:`matplotlib.figure.Figure` objects that are not
registered with pyplot, so no GUI backend is touched and nothing leaks between
studies.  PNGs are rendered by the Agg canvas into memory and written with
:func:`servoshape._io.atomic_write_bytes`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._io import atomic_write_bytes
from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.figure import Figure

__all__ = ["COLORS", "RC_PARAMS", "new_figure", "save_figure", "style"]

#: Colour cycle (colour-blind safe, Okabe-Ito order) used by every study figure.
COLORS: tuple[str, ...] = (
    "#0072B2",
    "#D55E00",
    "#009E73",
    "#CC79A7",
    "#E69F00",
    "#56B4E9",
    "#000000",
    "#F0E442",
)

#: matplotlib rc parameters applied by :func:`style` and :func:`new_figure`.
RC_PARAMS: dict[str, Any] = {
    "figure.figsize": (6.4, 3.6),
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.05,
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.4,
    "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-4, 5),
    "image.cmap": "viridis",
    "svg.fonttype": "none",
}


def _cycler() -> Any:
    from cycler import cycler

    return cycler(color=list(COLORS))


@contextmanager
def style() -> Iterator[dict[str, Any]]:
    """Apply the servoshape plot style inside a ``with`` block.

    Everything drawn inside the block (pyplot or :class:`~matplotlib.figure.Figure`
    objects) gets the shared colour cycle, font sizes, grid and spines; the
    previous rc settings come back when the block ends.

    Yields
    ------
    dict
        The rc parameters in force (a copy of :data:`RC_PARAMS` plus the colour cycle).

    Examples
    --------
    >>> import matplotlib
    >>> with style() as rc:
    ...     matplotlib.rcParams["axes.grid"]
    True
    >>> rc["savefig.dpi"]
    150
    """
    import matplotlib

    params: dict[str, Any] = {**RC_PARAMS, "axes.prop_cycle": _cycler()}
    rc: Any = params  # matplotlib types rc keys as a Literal of every rc name
    with matplotlib.rc_context(rc):
        yield dict(params)


def new_figure(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float] | None = None,
    sharex: bool = False,
    sharey: bool = False,
) -> tuple[Figure, Any]:
    """Create a styled figure and its axes without pyplot (no GUI, no global state).

    Parameters
    ----------
    nrows, ncols : int
        Grid of axes (>= 1 each).
    figsize : tuple of float, optional
        Width and height in inches; default 6.4 × (2.0 + 1.6·nrows), capped at 9.
    sharex, sharey : bool
        Share the x / y axis between the subplots.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or numpy.ndarray of Axes
        A single ``Axes`` for a 1×1 grid, else an array shaped ``(nrows, ncols)``
        squeezed like :func:`matplotlib.pyplot.subplots`.

    Examples
    --------
    >>> fig, ax = new_figure()
    >>> _ = ax.plot([0, 1], [0, 1])
    >>> fig, axes = new_figure(2, 1, sharex=True)
    >>> axes.shape
    (2,)
    """
    for pname, val in (("nrows", nrows), ("ncols", ncols)):
        if not isinstance(val, int) or isinstance(val, bool) or val < 1:
            msg = f"{pname} must be an integer >= 1; got {val!r}; pass the number of axes"
            raise ParameterError(msg)
    from matplotlib.figure import Figure

    if figsize is None:
        figsize = (6.4, min(9.0, 2.0 + 1.6 * nrows))
    with style():
        fig = Figure(figsize=figsize, layout="constrained")
        axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=True)
        # rc values are read at artist creation; the cycle must be set per axes
        for ax in fig.axes:
            ax.set_prop_cycle(_cycler())
    return fig, axes


def save_figure(fig: Any, path: str | os.PathLike[str], *, dpi: float | None = None) -> Path:
    """Render ``fig`` to PNG and write it to ``path`` atomically.

    The PNG carries no software/version metadata, so the same figure gives the
    same bytes on every run.  A pyplot-managed figure is closed afterwards
    (bare :class:`~matplotlib.figure.Figure` objects need no closing).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to save.
    path : str or os.PathLike
        Target file; must end in ``.png``.  Parent directories are created.
    dpi : float, optional
        Resolution; default :data:`RC_PARAMS` ``["savefig.dpi"]`` (150).

    Returns
    -------
    pathlib.Path
        The written file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> fig, ax = new_figure()
    >>> _ = ax.plot([0, 1, 2], [1, 0, 1])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = save_figure(fig, pathlib.Path(d) / "demo.png")
    ...     p.read_bytes()[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
    True
    """
    target = Path(path)
    if target.suffix.lower() != ".png":
        msg = f"path must name a .png file; got {str(target)!r}; use a file name ending in '.png'"
        raise ParameterError(msg)
    if not hasattr(fig, "savefig"):
        msg = f"fig must be a matplotlib Figure; got {type(fig).__name__}; pass the figure object"
        raise ParameterError(msg)
    buf = io.BytesIO()
    with style():
        fig.savefig(
            buf,
            format="png",
            dpi=float(dpi) if dpi is not None else RC_PARAMS["savefig.dpi"],
            metadata={"Software": None},
        )
    atomic_write_bytes(target, buf.getvalue())
    _close_if_pyplot(fig)
    return target


def _close_if_pyplot(fig: Any) -> None:
    import sys

    plt = sys.modules.get("matplotlib.pyplot")
    if plt is None:
        return
    manager = getattr(getattr(fig, "canvas", None), "manager", None)
    if manager is not None:
        plt.close(fig)
