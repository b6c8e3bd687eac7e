"""Write benchmark rows into benchmarks/RESULTS.md, one section per script.

Each script owns the section between ``<!-- NAME:start -->`` and
``<!-- NAME:end -->``; other sections are left untouched.  The file is
rewritten atomically.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

RESULTS = Path(__file__).with_name("RESULTS.md")
HEADER = (
    "# Benchmark results\n\nMeasured by the scripts in `benchmarks/` on the project's "
    "2-core machine; each row is the median over repeats, with the anchor timed in the "
    "same run.  Re-run a script to refresh its section.\n"
)
COLUMNS = ("what", "size", "median", "anchor", "anchor median", "ratio (anchor/ours)", "check")


def table(rows: Sequence[Sequence[object]], columns: Sequence[str] = COLUMNS) -> str:
    """Format rows as a Markdown table."""
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def update_section(
    name: str,
    title: str,
    rows: Sequence[Sequence[object]],
    command: str,
    notes: str = "",
    columns: Sequence[str] = COLUMNS,
) -> Path:
    """Replace (or append) the section ``name`` of RESULTS.md."""
    text = RESULTS.read_text() if RESULTS.exists() else HEADER
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    body = (
        f"{start}\n## {title}\n\nCommand: `{command}` — run {stamp}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}.\n\n"
        f"{table(rows, columns)}\n" + (f"\n{notes}\n" if notes else "") + f"{end}"
    )
    if start in text and end in text:
        before = text.split(start)[0]
        after = text.split(end, 1)[1]
        text = before + body + after
    else:
        text = text.rstrip("\n") + "\n\n" + body + "\n"
    fd, tmp = tempfile.mkstemp(dir=RESULTS.parent, prefix=".RESULTS.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, RESULTS)
    return RESULTS
