"""Every Python example in the user guide (docs/*.md) runs, and prints what the page shows.

The code blocks of one page run in order in one namespace, in a temporary
working directory, so a page reads like a session.  A ```` ```text ```` block
that directly follows a ```` ```python ```` block (only prose between) is the
output that block prints: words must match exactly (whitespace normalised),
integers exactly, other numbers to the digits the page states (one unit in the
last written digit, so rounding on another machine cannot fail it), and ``...``
stands for any text (timings and other machine-dependent output).
"""

from __future__ import annotations

import contextlib
import io
import math
import re
from pathlib import Path

import pytest

from servoshape.errors import SolverError

DOCS = Path(__file__).resolve().parents[1] / "docs"
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
PAGES = sorted(DOCS.glob("*.md"))
# optional extras: a page that needs a missing one is skipped with the extra's name
_EXTRAS = {"cvxpy": "conic", "clarabel": "conic", "dask": "sweep", "distributed": "sweep",
           "pyarrow": "sweep", "pandas": "sweep"}  # fmt: skip


def blocks(text: str) -> list[tuple[str, str, bool]]:
    """``(language, body, follows_previous)`` of every fenced block, in order."""
    out: list[tuple[str, str, bool]] = []
    last_end = 0
    for m in _FENCE.finditer(text):
        gap = text[last_end : m.start()]
        out.append((m.group(1), m.group(2), "```" not in gap))
        last_end = m.end()
    return out


def _tokens(text: str) -> list[str]:
    """Numbers, ``...`` and words of ``text`` (whitespace dropped)."""
    return re.findall(r"\.\.\.|" + _NUMBER.pattern + r"|[^\s\d.+-]+|[.+-]", text)


def _unit(token: str) -> float:
    """One unit in the last written digit of a number token."""
    mant, _, exp = token.lower().partition("e")
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 10.0 ** (-decimals + (int(exp) if exp else 0))


def matches(expected: str, got: str) -> str | None:
    """``None`` if ``got`` matches the page's ``expected`` output, else why not."""
    exp, out = _tokens(expected), _tokens(got)
    i = j = 0
    while i < len(exp):
        tok = exp[i]
        if tok == "...":
            # skip output until the next expected token (or to the end)
            if i + 1 == len(exp):
                return None
            nxt = exp[i + 1]
            while j < len(out) and not _same(nxt, out[j]):
                j += 1
            i += 1
            continue
        if j >= len(out):
            return f"output ended; the page expects {tok!r} next"
        if not _same(tok, out[j]):
            return f"the page shows {tok!r} where the code printed {out[j]!r}"
        i += 1
        j += 1
    if j < len(out):
        return f"the code printed more than the page shows, from {out[j]!r}"
    return None


def _same(page: str, printed: str) -> bool:
    if _NUMBER.fullmatch(page) and _NUMBER.fullmatch(printed):
        a, b = float(page), float(printed)
        if not (math.isfinite(a) and math.isfinite(b)):
            return a == b
        if re.fullmatch(r"[-+]?\d+", page):
            return a == b  # counts (samples, k*, taps) are exact
        return abs(a - b) <= _unit(page) * (1.0 + 1e-9)
    return page == printed


def test_docs_exist() -> None:
    assert PAGES, "docs/ has no pages"


def test_matcher_reads_numbers_to_the_stated_digits() -> None:
    assert matches("k* = 10 samples (0.46 ms)", "k* = 10 samples (0.463 ms)") is None
    assert matches("k* = 10", "k* = 11") is not None
    assert matches("fit 99.3 %", "fit 99.25 %") is None
    assert matches("took ... s, done", "took 1.234 s, done") is None
    assert matches("a b", "a b c") is not None


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_guide_examples_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": f"docs_{page.stem}"}
    printed: str | None = None
    for i, (lang, body, follows) in enumerate(blocks(page.read_text())):
        if lang == "python":
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    exec(compile(body, f"{page.name}[block {i}]", "exec"), namespace)
            except ModuleNotFoundError as exc:
                root = (exc.name or "").split(".")[0]
                if root not in _EXTRAS:
                    raise
                pytest.skip(f"{page.name} needs {root}: pip install servoshape[{_EXTRAS[root]}]")
            except SolverError as exc:
                if "is not installed" not in str(exc):  # servoshape's missing-extra message
                    raise
                pytest.skip(f"{page.name}: {exc}")
            except Exception as exc:  # pragma: no cover - reported as a test failure
                pytest.fail(f"{page.name} block {i} failed: {type(exc).__name__}: {exc}\n{body}")
            printed = buf.getvalue()
        elif lang == "text" and follows and printed is not None:
            why = matches(body, printed)
            if why is not None:
                pytest.fail(
                    f"{page.name} block {i}: {why}\n--- page:\n{body}--- printed:\n{printed}"
                )
            printed = None
        else:
            printed = None
