"""Seek tables from ``profile`` sweep stores (CSV / NPZ / JSON / C header)."""

from __future__ import annotations

__all__ = ["export_seek_table"]

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from .store import snapshot

_COLUMNS = (
    "variant",
    "distance",
    "samples",
    "filter_samples",
    "m1",
    "n1",
    "alpha",
    "peak_u",
    "peak_v",
    "overshoot",
    "residual",
    "settle_samples",
)


def seek_table_rows(
    store: str | os.PathLike[str], *, variant: int | None = None, partial: bool = False
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows a seek table of ``store`` holds, and the store's status.

    Only parts of the store's own configuration are read (the manifest's
    fingerprint digest), so a table never mixes configurations.  Without
    ``partial`` a store with missing, failed or damaged tasks is refused;
    with it, only the tasks stored with status ``ok`` are exported.
    """
    path = Path(store)
    status, stored = snapshot(path)
    if status["kind"] != "profile":
        msg = f"export_seek_table needs a 'profile' store; {path} holds kind {status['kind']!r}"
        raise ParameterError(msg)
    if not status["complete"] and not partial:
        damaged = (
            f", {status['n_damaged']} damaged parts (first {status['damaged'][0]})"
            if status["n_damaged"]
            else ""
        )
        msg = (
            f"store {path} is not complete ({status['n_done']} of {status['n_tasks']} tasks ok, "
            f"{status['n_failed']} failed, {status['n_missing']} missing{damaged}); run the "
            "sweep with --resume first, or export what is there with --partial"
        )
        raise ParameterError(msg)
    rows = [
        r for r in stored if r["status"] == "ok" and (variant is None or r["variant"] == variant)
    ]
    if not rows:
        which = f"variant {variant}" if variant is not None else "any task"
        msg = f"store {path} has no finished rows for {which}; pick one of the swept variants"
        raise ParameterError(msg)
    return rows, status


def export_seek_table(
    store: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    variant: int | None = None,
    partial: bool = False,
) -> Path:
    """Write a finished ``profile`` store as a seek table, one row per seek length.

    Columns (sorted by variant, then distance): ``variant, distance,
    samples, filter_samples, m1, n1, alpha, peak_u, peak_v, overshoot,
    residual, settle_samples`` (``m1, n1, alpha = -1`` where the method has
    none); ``plant``, ``method`` and ``shaper`` go into the metadata, so a
    table holds one of each.  Written with
    :func:`servoshape.export.export_arrays`: the suffix of ``out`` picks CSV,
    NPZ, JSON or a C header (``.h``, float and int16 fixed-point arrays).

    Parameters
    ----------
    store : path-like
        A complete store of kind ``profile``.
    out : path-like
        Output file (``.csv``, ``.npz``, ``.json`` or ``.h``), written atomically.
    variant : int, optional
        Keep only this plant variant.
    partial : bool, optional
        Export the finished tasks of an incomplete store (missing, failed
        and damaged tasks left out) instead of refusing it.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ParameterError
        If the store is not a complete ``profile`` sweep (unless
        ``partial``), mixes plants, methods or shapers, or ``out`` has
        another suffix.
    ConfigError
        If the store's manifest is damaged.
    """
    return write_seek_table(store, out, variant=variant, partial=partial)[0]


def write_seek_table(
    store: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    variant: int | None = None,
    partial: bool = False,
) -> tuple[Path, int, dict[str, Any]]:
    """:func:`export_seek_table`, also returning the row count and the store's status."""
    from ..export import export_arrays

    rows, status = seek_table_rows(store, variant=variant, partial=partial)
    path = Path(store)
    meta: dict[str, Any] = {"sweep": status["name"], "fingerprint": status["digest"]}
    for key in ("plant", "method", "shaper"):
        vals = sorted({str(r[key]) for r in rows})
        if len(vals) > 1:
            msg = (
                f"store {path} mixes {key} values {vals}; a seek table holds one {key}: "
                f"sweep one {key} per store"
            )
            raise ParameterError(msg)
        meta[key] = rows[0][key]
    rows.sort(key=lambda r: (r["variant"], r["distance"]))
    table = {c: np.asarray([r[c] for r in rows]) for c in _COLUMNS}
    table["alpha"] = np.where(np.isnan(table["alpha"]), -1.0, table["alpha"])  # firmware: no NaN
    written = Path(export_arrays(Path(out), table, metadata=meta).path)
    return written, len(rows), status
