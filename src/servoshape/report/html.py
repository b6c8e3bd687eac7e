"""One self-contained HTML page from the studies' ``summary.json`` files.

The page has no external resources: figures are embedded as base64 ``data:``
URIs, the style sheet is inline, there are no scripts and no web fonts, and a
Content-Security-Policy forbids loading anything else.  Every string taken
from a summary is escaped with :func:`html.escape`.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import importlib.metadata
import json
import math
import os
import platform
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._io import atomic_write_text
from ..errors import ParameterError

__all__ = ["build_report", "load_summaries", "render_report"]

#: keys of a summary shown in the study header rather than in its tables
_RESERVED = frozenset(
    {
        "name",
        "status",
        "elapsed_s",
        "error",
        "figures",
        "claims",
        "title",
        "description",
        "quick",
        "finished_at",
        "traceback",
    }
)
_CLAIM_KEYS = ("claim", "paper", "ours", "plant", "ok")
_IMAGE_TYPES = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".gif": "image/gif",
    ".svg": "image/svg+xml",
}
_DATA_SUFFIXES = (".csv", ".npz", ".npy", ".json", ".h", ".txt", ".toml")
_MAX_ROWS = 200
_MAX_DEPTH = 4
_MAX_INLINE = 12


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


# ---------------------------------------------------------------- loading


def load_summaries(
    out_dir: str | os.PathLike[str], *, order: Sequence[str] = ()
) -> list[tuple[str, dict[str, Any]]]:
    """Read every ``out_dir/NAME/summary.json``, the names in ``order`` first, then by name.

    ``order`` is the caller's study order (the studies runner passes its
    registry); the report layer does not import the studies.

    An unreadable summary (bad JSON, not an object) is returned as a failed
    study whose ``"error"`` says what is wrong, so the report still shows it.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory holding one sub-directory per study.

    Returns
    -------
    list of (str, dict)
        ``(name, summary)`` pairs.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = pathlib.Path(d, "demo").mkdir()
    ...     _ = pathlib.Path(d, "demo", "summary.json").write_text(json.dumps({"x": 1}))
    ...     load_summaries(d)
    [('demo', {'x': 1})]
    """
    root = Path(out_dir)
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(root.glob("*/summary.json")):
        name = path.parent.name
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            data = {"status": "failed", "error": f"summary.json unreadable: {exc}"}
        if not isinstance(data, dict):
            data = {
                "status": "failed",
                "error": f"summary.json holds a {type(data).__name__}, expected a JSON object",
            }
        found[name] = data
    names = [n for n in order if n in found]
    names += sorted(n for n in found if n not in names)
    return [(n, found[n]) for n in names]


# ---------------------------------------------------------------- values


def _fmt_float(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    if v == 0:
        return "0"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    a = abs(v)
    if 1e-3 <= a < 1e6:
        return f"{v:.6g}"
    return f"{v:.5g}"


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, str | int | float | bool)


def _scalar(v: Any) -> str:
    """Escaped HTML of a scalar value."""
    if v is None:
        return '<span class="na">—</span>'
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return _e(v)
    if isinstance(v, float):
        return _e(_fmt_float(v))
    return _e(v)


def _inline_list(v: Sequence[Any]) -> str:
    items = [_cell(x, _MAX_DEPTH) for x in v]
    if len(items) > _MAX_INLINE:
        shown = [*items[:6], "…", *items[-2:]]
        return f"[{', '.join(shown)}] <span class='note'>({len(items)} values)</span>"
    return f"[{', '.join(items)}]"


def _cell(v: Any, depth: int = 0) -> str:
    """Escaped HTML of a value inside a table cell (compact)."""
    if _is_scalar(v):
        return _scalar(v)
    if depth >= _MAX_DEPTH:
        return f"<code>{_e(json.dumps(v, default=str)[:200])}</code>"
    if isinstance(v, Mapping):
        parts = [f"{_e(k)}: {_cell(x, depth + 1)}" for k, x in v.items()]
        return "; ".join(parts) if parts else '<span class="na">{}</span>'
    if isinstance(v, list | tuple):
        if v and all(isinstance(x, Mapping) for x in v):
            return f'<span class="note">{len(v)} records</span>'
        return _inline_list(v)
    return _e(v)


def _humanize(key: str) -> str:
    return key.replace("_", " ").strip()


def _table(rows: Sequence[Mapping[str, Any]], *, caption: str | None = None) -> str:
    columns: list[str] = []
    for row in rows:
        for k in row:
            if k not in columns:
                columns.append(str(k))
    out = ['<div class="table-wrap"><table class="data">']
    if caption:
        out.append(f"<caption>{_e(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_e(c)}</th>" for c in columns) + "</tr></thead>")
    out.append("<tbody>")
    for row in rows[:_MAX_ROWS]:
        cells = "".join(f"<td>{_cell(row.get(c, None), 1)}</td>" for c in columns)
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table></div>")
    if len(rows) > _MAX_ROWS:
        out.append(f'<p class="note">showing the first {_MAX_ROWS} of {len(rows)} rows</p>')
    return "".join(out)


def _matrix(rows: Sequence[Sequence[Any]]) -> str:
    width = max((len(r) for r in rows), default=0)
    if len(rows) > _MAX_ROWS or width > 20:
        return f'<p class="note">array of {len(rows)} × {width} values (see the data files)</p>'
    body = "".join("<tr>" + "".join(f"<td>{_cell(x, 1)}</td>" for x in r) + "</tr>" for r in rows)
    return f'<div class="table-wrap"><table class="data matrix"><tbody>{body}</tbody></table></div>'


def _block(v: Any, depth: int) -> str:
    """Escaped HTML of a value as a block (tables, definition lists)."""
    if _is_scalar(v):
        return _scalar(v)
    if depth >= _MAX_DEPTH:
        return f"<code>{_e(json.dumps(v, default=str)[:500])}</code>"
    if isinstance(v, Mapping):
        return _deflist(v, depth)
    if isinstance(v, list | tuple):
        if not v:
            return '<span class="na">(empty)</span>'
        if all(isinstance(x, Mapping) for x in v):
            return _table(list(v))
        if all(isinstance(x, list | tuple) for x in v) and all(_is_scalar(y) for x in v for y in x):
            return _matrix(list(v))
        return _inline_list(v)
    return _e(v)


def _deflist(d: Mapping[str, Any], depth: int) -> str:
    if not d:
        return '<span class="na">(empty)</span>'
    items = "".join(
        f"<dt>{_e(_humanize(str(k)))}</dt><dd>{_block(x, depth + 1)}</dd>" for k, x in d.items()
    )
    return f"<dl>{items}</dl>"


def _short(v: Any) -> bool:
    """Scalars and short lists of scalars go into the key/value table."""
    if _is_scalar(v):
        return True
    return isinstance(v, list | tuple) and len(v) <= _MAX_INLINE and all(_is_scalar(x) for x in v)


def _results(summary: Mapping[str, Any]) -> str:
    items = [(str(k), v) for k, v in summary.items() if k not in _RESERVED]
    scalars = [(k, v) for k, v in items if _short(v)]
    others = [(k, v) for k, v in items if not _short(v)]
    out: list[str] = []
    if scalars:
        rows = "".join(
            f"<tr><th scope='row'>{_e(_humanize(k))}</th><td>{_cell(v)}</td></tr>"
            for k, v in scalars
        )
        out.append(
            '<h3>Results</h3><div class="table-wrap"><table class="data kv">'
            f"<tbody>{rows}</tbody></table></div>"
        )
    for k, v in others:
        out.append(f"<h3>{_e(_humanize(k))}</h3>{_block(v, 0)}")
    return "".join(out)


# ---------------------------------------------------------------- figures


def _data_uri(path: Path) -> str:
    mime = _IMAGE_TYPES.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _figure_entries(study_dir: Path, summary: Mapping[str, Any]) -> list[tuple[str, str]]:
    """``(file, caption)`` pairs: the summary's list, then PNGs it does not list."""
    listed: list[tuple[str, str]] = []
    figs = summary.get("figures")
    if isinstance(figs, list):
        for f in figs:
            if isinstance(f, Mapping) and f.get("file"):
                listed.append((str(f["file"]), str(f.get("caption") or "")))
            elif isinstance(f, str) and f:
                listed.append((f, ""))
    seen = {str((study_dir / f).resolve()) for f, _ in listed}
    extra = [
        (p.name, _humanize(p.stem))
        for p in sorted(study_dir.glob("*.png"))
        if str(p.resolve()) not in seen
    ]
    return listed + extra


class _Counter:
    def __init__(self) -> None:
        self.n = 0

    def next(self) -> int:
        self.n += 1
        return self.n


def _figures(study_dir: Path, summary: Mapping[str, Any], counter: _Counter) -> str:
    entries = _figure_entries(study_dir, summary)
    if not entries:
        return ""
    root = study_dir.resolve()
    out = ['<h3>Figures</h3><div class="figures">']
    for file, caption in entries:
        path = (study_dir / file).resolve()
        if not path.is_relative_to(root):
            out.append(
                f'<p class="missing">figure {_e(file)} lies outside the study directory; '
                "not embedded</p>"
            )
            continue
        if not path.is_file():
            out.append(f'<p class="missing">figure file {_e(file)} not found</p>')
            continue
        n = counter.next()
        label = caption or _humanize(path.stem)
        out.append(
            f'<figure id="fig-{n}"><img src="{_data_uri(path)}" alt="{_e(label)}">'
            f"<figcaption><b>Figure {n}.</b> {_e(label)} "
            f'<span class="file">({_e(file)})</span></figcaption></figure>'
        )
    out.append("</div>")
    return "".join(out)


def _data_files(out_dir: Path, study_dir: Path) -> str:
    files = [
        p
        for p in sorted(study_dir.iterdir())
        if p.is_file()
        and p.suffix.lower() in _DATA_SUFFIXES
        and p.name != "summary.json"
        and not p.name.startswith(".")
    ]
    if not files:
        return ""
    items = "".join(
        f'<li><a href="{_e(p.relative_to(out_dir).as_posix())}">{_e(p.name)}</a> '
        f'<span class="note">{_size(p.stat().st_size)}</span></li>'
        for p in files
    )
    return f'<h3>Data files</h3><ul class="files">{items}</ul>'


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    if n < 1024**2:
        return f"{n / 1024:.1f} kB"
    return f"{n / 1024**2:.1f} MB"


# ---------------------------------------------------------------- page parts


def _anchor(name: str, used: set[str]) -> str:
    base = "study-" + (re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-") or "x")
    anchor, i = base, 2
    while anchor in used:
        anchor, i = f"{base}-{i}", i + 1
    used.add(anchor)
    return anchor


def _status(summary: Mapping[str, Any]) -> str:
    s = summary.get("status")
    return str(s) if s is not None else "unknown"


def _badge(status: str) -> str:
    cls = {"ok": "pass", "failed": "fail"}.get(status, "unknown")
    text = {"ok": "✓ ok", "failed": "✗ failed"}.get(status, status)
    return f'<span class="badge {cls}">{_e(text)}</span>'


def _check(ok: Any) -> str:
    if ok is True:
        return '<span class="badge pass" title="within tolerance">✓ within tolerance</span>'
    if ok is False:
        return '<span class="badge fail" title="outside tolerance">✗ outside tolerance</span>'
    return '<span class="na" title="not checked">—</span>'


def _claims_table(studies: Sequence[tuple[str, str, dict[str, Any]]]) -> tuple[str, dict[str, int]]:
    counts = {"pass": 0, "fail": 0, "unchecked": 0}
    rows: list[str] = []
    for name, anchor, summary in studies:
        link = f'<a href="#{anchor}">{_e(name)}</a>'
        if _status(summary) == "failed":
            rows.append(
                f'<tr class="failed"><td>{link}</td><td colspan="5">{_badge("failed")} '
                f"<code>{_e(summary.get('error', 'no error message recorded'))}</code></td></tr>"
            )
        claims = summary.get("claims")
        if not isinstance(claims, list):
            continue
        for c in claims:
            if not isinstance(c, Mapping):
                c = {"claim": c}
            ok = c.get("ok")
            counts["pass" if ok is True else "fail" if ok is False else "unchecked"] += 1
            extra = [(k, v) for k, v in c.items() if k not in _CLAIM_KEYS]
            notes = "".join(
                f'<div class="note">{_e(_humanize(str(k)))}: {_cell(v, 1)}</div>' for k, v in extra
            )
            cls = ' class="claim-fail"' if ok is False else ""
            rows.append(
                f"<tr{cls}><td>{link}</td><td>{_cell(c.get('claim'), 1)}{notes}</td>"
                f"<td class='num'>{_cell(c.get('paper'), 1)}</td>"
                f"<td class='num'>{_cell(c.get('ours'), 1)}</td>"
                f"<td>{_cell(c.get('plant'), 1)}</td><td>{_check(ok)}</td></tr>"
            )
    if not rows:
        body = '<p class="na">No study recorded any claims.</p>'
    else:
        body = (
            '<div class="table-wrap"><table class="data claims"><thead><tr>'
            "<th>study</th><th>claim</th><th>paper</th><th>ours</th><th>plant</th><th>check</th>"
            f"</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
        )
    return body, counts


def _versions() -> list[tuple[str, str]]:
    out = []
    for dist in ("servoshape", "numpy", "scipy", "matplotlib"):
        try:
            out.append((dist, importlib.metadata.version(dist)))
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            out.append((dist, "not installed"))
    out.append(("Python", platform.python_version()))
    return out


def _study_section(
    out_dir: Path, name: str, anchor: str, summary: dict[str, Any], counter: _Counter
) -> str:
    status = _status(summary)
    study_dir = out_dir / name
    title = summary.get("title")
    meta = [_badge(status)]
    if isinstance(summary.get("elapsed_s"), int | float):
        meta.append(f"{_e(_fmt_float(round(float(summary['elapsed_s']), 2)))} s")
    if summary.get("quick") is True:
        meta.append('<span class="badge unknown">quick run</span>')
    if summary.get("finished_at"):
        meta.append(f"finished {_e(summary['finished_at'])}")
    out = [f'<section class="study {_e(status)}" id="{anchor}">']
    heading = f"{_e(name)}" + (f" — {_e(title)}" if title else "")
    out.append(f"<h2>{heading}</h2><p class='meta'>{' · '.join(meta)}</p>")
    if summary.get("description"):
        out.append(f"<p class='description'>{_e(summary['description'])}</p>")
    if status == "failed":
        tb = study_dir / "traceback.txt"
        tb_link = (
            f' (<a href="{_e(tb.relative_to(out_dir).as_posix())}">traceback</a>)'
            if tb.is_file()
            else ""
        )
        out.append(
            f"<div class='error'><b>This study failed:</b> "
            f"<code>{_e(summary.get('error', 'no error message recorded'))}</code>{tb_link}</div>"
        )
    claims = summary.get("claims")
    if isinstance(claims, list) and claims:
        n_ok = sum(1 for c in claims if isinstance(c, Mapping) and c.get("ok") is True)
        n_bad = sum(1 for c in claims if isinstance(c, Mapping) and c.get("ok") is False)
        out.append(
            f"<p class='meta'>{len(claims)} claim{'' if len(claims) == 1 else 's'}: "
            f"{n_ok} within tolerance, "
            f"{n_bad} outside, {len(claims) - n_ok - n_bad} not checked "
            "(see the <a href='#claims'>summary table</a>)</p>"
        )
    if study_dir.is_dir():
        out.append(_figures(study_dir, summary, counter))
    out.append(_results(summary))
    if study_dir.is_dir():
        out.append(_data_files(out_dir, study_dir))
    out.append('<p class="top"><a href="#top">↑ top</a></p></section>')
    return "".join(out)


def render_report(
    out_dir: str | os.PathLike[str],
    *,
    command: str | None = None,
    title: str = "servoshape reproduction report",
    now: _dt.datetime | None = None,
    order: Sequence[str] = (),
) -> str:
    """Return the report page for the study directories in ``out_dir`` as a string.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory holding ``NAME/summary.json`` (and figures) for each study.
    command : str, optional
        The command line that produced the results, shown in the header.
    title : str
        Page title.
    now : datetime.datetime, optional
        Time stamp for the header (default: now, UTC).

    Returns
    -------
    str
        A complete HTML document.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     page = render_report(d, command="servoshape reproduce all --out results")
    >>> page.startswith("<!DOCTYPE html>")
    True
    >>> "No study results" in page
    True
    """
    root = Path(out_dir)
    if root.exists() and not root.is_dir():
        msg = f"out_dir must be a directory; got the file {str(root)!r}; pass the --out directory"
        raise ParameterError(msg)
    when = (now or _dt.datetime.now(_dt.UTC)).replace(microsecond=0)
    summaries = load_summaries(root, order=order) if root.is_dir() else []
    used: set[str] = set()
    studies = [(name, _anchor(name, used), s) for name, s in summaries]
    counter = _Counter()
    sections = [_study_section(root, n, a, s, counter) for n, a, s in studies]
    claims_html, counts = _claims_table(studies)

    statuses = [_status(s) for _, _, s in studies]
    n_ok, n_failed = statuses.count("ok"), statuses.count("failed")
    overview = (
        f"{len(studies)} stud{'y' if len(studies) == 1 else 'ies'}: {n_ok} ok, "
        f"{n_failed} failed"
        + (f", {len(studies) - n_ok - n_failed} unknown" if len(studies) - n_ok - n_failed else "")
        + f" · claims: {counts['pass']} within tolerance, {counts['fail']} outside, "
        f"{counts['unchecked']} not checked · {counter.n} figures"
    )
    toc = "".join(
        f'<li><a href="#{a}">{_e(n)}</a> {_badge(_status(s))}</li>' for n, a, s in studies
    )
    vers = _versions()
    versions = " · ".join(f"{_e(k)} {_e(v)}" for k, v in vers)
    cmd = command if command is not None else f"servoshape.report.build_report({str(root)!r})"
    body_sections = "".join(sections) or (
        '<p class="na">No study results found in this directory. Run '
        "<code>servoshape reproduce all --out DIR</code> first.</p>"
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta http-equiv="Content-Security-Policy" content="{_CSP}">
<meta name="generator" content="servoshape {_e(dict(vers)["servoshape"])}">
<link rel="icon" href="data:,">
<title>{_e(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header id="top">
<h1>{_e(title)}</h1>
<p class="meta">Generated {_e(when.isoformat().replace("+00:00", "Z"))} · {versions}</p>
<p class="meta">Command: <code>{_e(cmd)}</code></p>
<p class="meta">Results directory: <code>{_e(root.resolve())}</code></p>
<p class="overview">{_e(overview)}</p>
</header>
<nav class="toc" aria-label="Contents"><h2>Contents</h2><ol>
<li><a href="#claims">Claims: paper vs. ours</a></li>{toc}</ol></nav>
<main>
<section id="claims"><h2>Claims: paper vs. ours</h2>
<p class="meta">Each row is a number or statement from a paper next to what this reproduction
obtained and on which plant; ✓ marks a result within the study's tolerance.</p>
{claims_html}</section>
{body_sections}
</main>
<footer><p class="meta">servoshape · self-contained report: figures are embedded, nothing is
loaded from the network.</p></footer>
</body>
</html>
"""


def build_report(
    out_dir: str | os.PathLike[str],
    *,
    command: str | None = None,
    title: str = "servoshape reproduction report",
    order: Sequence[str] = (),
) -> Path:
    """Write ``out_dir/report.html`` from every study summary found in ``out_dir``.

    One self-contained page: a claims table (paper vs. ours, with a
    within-tolerance marker where a claim carries ``"ok"``), a table of
    contents, and a section per study with its embedded figures, its result
    tables and links to its data files.  Written atomically.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory holding ``NAME/summary.json`` for each study (as written by
        ``servoshape reproduce``).  Created if missing.
    command : str, optional
        The command line that produced the results (shown in the header).
    title : str
        Page title.

    Returns
    -------
    pathlib.Path
        ``out_dir/report.html``.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     study = pathlib.Path(d, "demo")
    ...     study.mkdir()
    ...     claims = [{"claim": "seek time", "paper": "5.6 ms", "ours": "5.58 ms", "ok": True}]
    ...     _ = (study / "summary.json").write_text(json.dumps({"status": "ok", "claims": claims}))
    ...     path = build_report(d)
    ...     page = path.read_text()
    ...     (path.name, "5.58 ms" in page, "within tolerance" in page)
    ('report.html', True, True)
    """
    root = Path(out_dir)
    page = render_report(root, command=command, title=title, order=order)
    return atomic_write_text(root / "report.html", page)


#: nothing but inline style and data: images may load (a browser enforces it)
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_CSS = """
:root{--fg:#1d2330;--muted:#5b6475;--line:#d9dee7;--bg:#ffffff;--soft:#f5f7fa;
--accent:#0b5cad;--pass:#116b35;--pass-bg:#e3f4e8;--fail:#a11d1d;--fail-bg:#fbe5e5;
--unk:#6b5a00;--unk-bg:#f7f1d5}
*{box-sizing:border-box}
html{font-size:16px}
body{margin:0 auto;max-width:1180px;padding:1.5rem 2rem 3rem;color:var(--fg);background:var(--bg);
font-family:system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,"Noto Sans",
"Liberation Sans",sans-serif;line-height:1.5;font-variant-numeric:tabular-nums}
h1{font-size:1.9rem;margin:.2rem 0 .4rem;letter-spacing:-.01em}
h2{font-size:1.45rem;margin:2.4rem 0 .3rem;padding-bottom:.25rem;
border-bottom:2px solid var(--line)}
h3{font-size:1.1rem;margin:1.6rem 0 .5rem;color:#2a3346}
a{color:var(--accent);text-decoration:none}a:hover{text-decoration:underline}
code{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,"Liberation Mono",monospace;
font-size:.86em;background:var(--soft);padding:.05em .3em;border-radius:3px;word-break:break-word}
header{border-bottom:1px solid var(--line);padding-bottom:.8rem}
.meta{color:var(--muted);font-size:.9rem;margin:.2rem 0}
.overview{font-weight:600;margin:.6rem 0 0}
.note{color:var(--muted);font-size:.82rem}
.na{color:#99a1b0}
nav.toc{background:var(--soft);border:1px solid var(--line);border-radius:6px;
padding:.6rem 1.2rem;margin:1.2rem 0}
nav.toc h2{font-size:1rem;margin:.2rem 0;border:0;padding:0}
nav.toc ol{margin:.3rem 0;padding-left:1.4rem}nav.toc li{margin:.15rem 0}
.table-wrap{overflow-x:auto;margin:.4rem 0 1rem}
table.data{border-collapse:collapse;font-size:.9rem;min-width:40%}
table.data caption{caption-side:top;text-align:left;color:var(--muted);padding:.2rem 0}
table.data th,table.data td{border-bottom:1px solid var(--line);padding:.35rem .7rem;
text-align:left;vertical-align:top}
table.data thead th{background:#eef1f6;border-bottom:2px solid #c5ccd8;font-weight:600;
white-space:nowrap;position:sticky;top:0}
table.data tbody tr:nth-child(even){background:#fafbfd}
table.data tbody tr:hover{background:#eef4fb}
table.kv th{font-weight:500;color:#2a3346;white-space:nowrap;background:transparent}
table.claims{width:100%}
table.claims{table-layout:fixed}
table.claims th:nth-child(1){width:13%}table.claims th:nth-child(2){width:24%}
table.claims th:nth-child(3){width:17%}table.claims th:nth-child(4){width:21%}
table.claims th:nth-child(5){width:12%}table.claims th:nth-child(6){width:13%}
table.claims td{overflow-wrap:break-word}table.claims .badge{white-space:normal}
table.claims td.num{font-variant-numeric:tabular-nums}
tr.failed td{background:var(--fail-bg)}
tr.claim-fail td{background:#fff6f6}
.badge{display:inline-block;font-size:.78rem;font-weight:600;padding:.05rem .5rem;
border-radius:999px;white-space:nowrap}
.badge.pass{color:var(--pass);background:var(--pass-bg)}
.badge.fail{color:var(--fail);background:var(--fail-bg)}
.badge.unknown{color:var(--unk);background:var(--unk-bg)}
.error{border-left:4px solid var(--fail);background:var(--fail-bg);padding:.6rem .9rem;
margin:.8rem 0;border-radius:0 4px 4px 0}
.figures{display:grid;grid-template-columns:repeat(auto-fit,minmax(460px,1fr));gap:1.2rem}
figure{margin:0;border:1px solid var(--line);border-radius:6px;padding:.6rem;background:#fff;
break-inside:avoid}
figure img{display:block;max-width:100%;height:auto;margin:0 auto}
figcaption{font-size:.86rem;color:#353d4d;margin-top:.4rem}
figcaption .file{color:var(--muted);font-size:.78rem}
.missing{color:var(--fail);font-size:.9rem}
dl{margin:.3rem 0 .8rem;display:grid;grid-template-columns:max-content 1fr;gap:.2rem 1rem}
dt{font-weight:500;color:#2a3346}dd{margin:0}
dd dl{margin:0}
ul.files{columns:2;padding-left:1.2rem}
p.top{text-align:right;font-size:.85rem;margin-top:1.2rem}
footer{margin-top:3rem;border-top:1px solid var(--line);padding-top:.6rem}
@media (max-width:700px){body{padding:1rem}.figures{grid-template-columns:1fr}dl{display:block}}
@media print{nav.toc,p.top{display:none}h2{break-before:auto}body{max-width:none}}
"""
