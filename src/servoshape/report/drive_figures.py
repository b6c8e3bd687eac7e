"""Figures of the drive report (``servoshape report --plant FILE``), from computed data only.

The computation lives in :mod:`servoshape.studies.drive`; these functions only
draw what it returns (frequencies, responses, settle times), so the drive study
never imports matplotlib at module level and the figures can be re-drawn from
``summary.json`` data.
"""

from __future__ import annotations

__all__ = ["fit_figure", "loop_figure", "table_figure"]

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .figures import new_figure

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.figure import Figure


def _db(x: Any) -> Any:
    return 20.0 * np.log10(np.maximum(np.abs(np.asarray(x)), 1e-300))


def fit_figure(curves: Sequence[dict[str, Any]], *, unit: str = "") -> Figure:
    """Measured against fitted FRF (magnitude, phase) and the residual, one colour per drive.

    Parameters
    ----------
    curves : sequence of dict
        Each with ``label``, ``freq`` (Hz, shape (n,)), ``measured`` and
        ``model`` (complex, shape (n,)).
    unit : str
        Response unit for the magnitude axis label (e.g. ``"um/A"``).

    Examples
    --------
    >>> f = np.array([10.0, 100.0])
    >>> fig = fit_figure([{"label": "a", "freq": f, "measured": 1 / f, "model": 1.01 / f}])
    >>> len(fig.axes)
    3
    """
    fig, ax = new_figure(3, 1, sharex=True, figsize=(6.4, 7.0))
    for c in curves:
        f = np.asarray(c["freq"], float)
        hm = np.asarray(c["measured"], complex)
        hf = np.asarray(c["model"], complex)
        (line,) = ax[0].semilogx(f, _db(hm), lw=1.0, label=f"{c['label']} measured")
        ax[0].semilogx(f, _db(hf), "--", color=line.get_color(), lw=1.0, label="fit")
        ax[1].semilogx(f, np.degrees(np.angle(hm)), lw=1.0, color=line.get_color())
        ax[1].semilogx(f, np.degrees(np.angle(hf)), "--", lw=1.0, color=line.get_color())
        ax[2].semilogx(f, _db(hf / hm), lw=1.0, color=line.get_color(), label=c["label"])
    ax[0].set_ylabel(f"|P| dB{f' ({unit})' if unit else ''}")
    ax[0].set_title("Measured FRF and the fitted plant")
    ax[0].legend(ncol=2)
    ax[1].set_ylabel("phase (deg)")
    ax[2].set_ylabel("fit / measured (dB)")
    ax[2].set_xlabel("frequency (Hz)")
    return fig


def loop_figure(curves: Sequence[dict[str, Any]], *, title: str = "") -> Figure:
    """|S| and |T| of the loop on every variant (and loop gain), in dB.

    Parameters
    ----------
    curves : sequence of dict
        Each with ``label``, ``freq`` (Hz), ``s`` and ``t`` (complex, same shape).
    title : str
        Axes title.

    Examples
    --------
    >>> f = np.array([10.0, 100.0])
    >>> fig = loop_figure([{"label": "a", "freq": f, "s": f / 100, "t": 1 - f / 100}])
    >>> len(fig.axes)
    2
    """
    fig, ax = new_figure(2, 1, sharex=True, figsize=(6.4, 5.4))
    top = -np.inf
    for c in curves:
        f = np.asarray(c["freq"], float)
        s_db = _db(c["s"])
        top = max(top, float(np.max(s_db)))
        (line,) = ax[0].semilogx(f, s_db, lw=1.0, label=c["label"])
        ax[1].semilogx(f, _db(c["t"]), lw=1.0, color=line.get_color())
    ax[0].axhline(6.0, color="0.4", lw=0.8, ls=":", label="6 dB")
    # the low-frequency slope would squeeze the peak region, where the margins live
    ax[0].set_ylim(-60.0, max(10.0, top + 3.0))
    ax[0].set_ylabel("|S| (dB)")
    ax[0].set_title(title or "Sensitivity and complementary sensitivity per variant")
    ax[0].legend(ncol=2, fontsize=6, loc="lower right")
    ax[1].set_ylabel("|T| (dB)")
    ax[1].set_xlabel("frequency (Hz)")
    return fig


def table_figure(lengths: Any, k_star: Any, worst: Any, *, dt: float, unit: str = "") -> Figure:
    """Seek-table rows: designed k* and the worst settle over the variants, in ms.

    Parameters
    ----------
    lengths : array_like, shape (L,)
        Seek lengths (output units).
    k_star : array_like of int, shape (L,)
        Designed settle samples.
    worst : array_like of float, shape (L,)
        Worst settle samples over the variants (``nan`` when one never settles).
    dt : float
        Sample period (s).
    unit : str
        Output unit for the axis label.

    Examples
    --------
    >>> fig = table_figure([1, 10], [5, 9], [6, 10], dt=1e-4)
    >>> len(fig.axes)
    1
    """
    fig, ax = new_figure()
    L = np.asarray(lengths, float)
    ax.semilogx(L, 1e3 * dt * np.asarray(k_star, float), "o-", ms=3, label="designed k*")
    ax.semilogx(L, 1e3 * dt * np.asarray(worst, float), "s--", ms=3, label="worst over variants")
    ax.set_xlabel(f"seek length{f' ({unit})' if unit else ''}")
    ax.set_ylabel("settle time (ms)")
    ax.set_title("Seek table: designed and verified settle times")
    ax.legend()
    return fig
