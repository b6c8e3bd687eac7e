"""The HTML report: self-contained, every figure embedded, claims table, escaping, failures."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from servoshape.errors import ParameterError
from servoshape.report import build_report, load_summaries, new_figure, render_report, save_figure

HOSTILE = (
    "<script>alert('x')</script> & \"quoted\" </table>"
    "<img src=//evil.example/x.png onerror=alert(1)>"
)


def _png(path: Path, seed: int) -> Path:
    fig, ax = new_figure(figsize=(2.0, 1.4))
    ax.plot([0, 1, 2, 3], [seed, seed + 1, seed - 1, seed])
    ax.set_title(f"synthetic {seed}")
    return save_figure(fig, path, dpi=40)


def _write(study: Path, summary: dict) -> None:
    study.mkdir(parents=True, exist_ok=True)
    (study / "summary.json").write_text(json.dumps(summary))


def make_studies(root: Path) -> dict[str, list[Path]]:
    """Four synthetic study directories; returns the PNGs of each."""
    pngs: dict[str, list[Path]] = {}
    alpha = root / "alpha"
    pngs["alpha"] = [
        _png(alpha / "seek.png", 1),
        _png(alpha / "spectrum.png", 2),
        _png(alpha / "zz_unlisted.png", 3),
    ]
    (alpha / "profile.csv").write_text("t,u\n0,1\n")
    _write(
        alpha,
        {
            "name": "alpha",
            "status": "ok",
            "elapsed_s": 1.25,
            "title": "Alpha reproduction",
            "claims": [
                {
                    "claim": "seek time",
                    "paper": "5.6 ms",
                    "ours": 5.58,
                    "plant": "zhou2005",
                    "ok": True,
                },
                {"claim": "residual", "paper": 0.01, "ours": 0.05, "plant": "nss-v1", "ok": False},
                {"claim": "band", "paper": "475 Hz", "ours": "471 Hz", "tolerance": "±5 %"},
            ],
            "figures": [
                {"file": "seek.png", "caption": "Seek profile, 2e4 tracks"},
                {"file": "spectrum.png", "caption": "Residual spectrum"},
                {"file": "missing.png", "caption": "not there"},
                {"file": "../outside.png", "caption": "escapes"},
            ],
            "n_samples": 279,
            "settle_ms": 0.123456789,
            "converged": True,
            "gains": [1.0, 2.5, 3.0],
            "table_rows": [
                {"shaper": "ZV", "duration_ms": 0.5},
                {"shaper": "EI", "duration_ms": 1.0, "hump": 2},
            ],
            "solver": {"name": "highs", "options": {"tol": 1e-9, "presolve": "on"}},
            "matrix": [[1, 2], [3, 4]],
        },
    )
    _png(root / "outside.png", 9)  # must not be embedded through "../outside.png"
    beta = root / "beta"
    pngs["beta"] = [_png(beta / "b_second.png", 5), _png(beta / "a_first.png", 4)]
    _write(
        beta,
        {
            "status": "ok",
            "claims": [{"claim": HOSTILE, "paper": HOSTILE, "ours": 1, "plant": HOSTILE}],
            HOSTILE: HOSTILE,
            "nested": {HOSTILE: [{"k": HOSTILE}]},
        },
    )
    _write(
        root / "gamma", {"name": "gamma", "status": "failed", "error": "ValueError: bad <b>x</b>"}
    )
    (root / "gamma" / "traceback.txt").write_text("Traceback ...\n")
    (root / "delta").mkdir()
    (root / "delta" / "summary.json").write_text("{not json")
    return pngs


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, dict[str, list[Path]]]:
    # one report for the module (the tests only read it): building it draws the PNGs
    root = tmp_path_factory.mktemp("report")
    pngs = make_studies(root)
    path = build_report(root, command="servoshape reproduce all --out <dir>")
    return path, path.read_text(encoding="utf-8"), pngs


class _TagBalance(HTMLParser):
    VOID = frozenset({"meta", "link", "img", "br", "hr", "input", "wbr"})

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.srcs: list[str] = []
        self.hrefs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for k, v in attrs:
            if k == "src":
                self.srcs.append(v or "")
            if k == "href":
                self.hrefs.append(v or "")
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()


def _parse(page: str) -> _TagBalance:
    p = _TagBalance()
    p.feed(page)
    p.close()
    return p


def test_page_is_self_contained(report):
    path, page, _ = report
    assert path.name == "report.html"
    assert "http://" not in page
    assert "https://" not in page
    assert "<script" not in page.lower()
    assert "@import" not in page
    assert "url(" not in page
    parsed = _parse(page)
    assert parsed.srcs, "no src attributes at all"
    assert all(s.startswith("data:image/") for s in parsed.srcs), parsed.srcs
    # links are in-page anchors, data: or relative files inside the results directory
    for href in parsed.hrefs:
        assert href.startswith(("#", "data:")) or not re.match(r"^[a-z]+:|^/|\.\.", href), href
    assert "Content-Security-Policy" in page


def test_html_is_well_formed(report):
    _, page, _ = report
    parsed = _parse(page)
    assert parsed.errors == []
    assert parsed.stack == []


def test_every_figure_is_embedded_once_and_outside_files_are_not(report):
    path, page, pngs = report
    all_pngs = [p for ps in pngs.values() for p in ps]
    assert page.count("<img ") == len(all_pngs) == 5
    for png in all_pngs:
        assert base64.b64encode(png.read_bytes()).decode() in page, png.name
    outside = base64.b64encode((path.parent / "outside.png").read_bytes()).decode()
    assert outside not in page
    assert "lies outside the study directory" in page
    assert "figure file missing.png not found" in page
    # listed figures keep their order and captions; unlisted PNGs follow
    i_seek, i_spec, i_extra = (page.index(s) for s in ("seek.png)", "spectrum.png)", "zz_unlisted"))
    assert i_seek < i_spec < i_extra
    assert "Seek profile, 2e4 tracks" in page
    # without a "figures" list every PNG is shown, sorted by name
    assert page.index("(a_first.png)") < page.index("(b_second.png)")
    assert re.findall(r"<b>Figure (\d+)\.</b>", page) == ["1", "2", "3", "4", "5"]


def test_claims_table(report):
    _, page, _ = report
    claims = page[page.index('<section id="claims">') : page.index("</section>")]
    for col in ("study", "claim", "paper", "ours", "plant", "check"):
        assert f"<th>{col}</th>" in claims
    assert claims.count("✓ within tolerance") == 1
    assert claims.count("✗ outside tolerance") == 1
    assert "5.6 ms" in claims
    assert "5.58" in claims
    assert "zhou2005" in claims
    assert "tolerance: ±5 %" in claims  # extra claim keys shown as notes
    assert "claims: 1 within tolerance, 1 outside, 2 not checked" in page
    # a failed study appears in the claims table with its error
    assert 'class="failed"' in claims
    assert "bad &lt;b&gt;x&lt;/b&gt;" in claims


def test_hostile_strings_are_escaped(report):
    _, page, _ = report
    assert HOSTILE not in page
    assert "<script>" not in page
    assert "evil.example" in page  # present, but only as escaped text
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; &quot;quoted&quot;" in page
    assert _parse(page).errors == []


def test_failed_and_unreadable_studies_are_shown_as_failed(report):
    _, page, _ = report
    gamma = page[page.index('id="study-gamma"') :]
    gamma = gamma[: gamma.index("</section>")]
    assert "✗ failed" in gamma
    assert "This study failed" in gamma
    assert "ValueError: bad &lt;b&gt;x&lt;/b&gt;" in gamma
    assert 'href="gamma/traceback.txt"' in gamma
    delta = page[page.index('id="study-delta"') :]
    assert "summary.json unreadable" in delta[: delta.index("</section>")]
    assert "4 studies: 2 ok, 2 failed" in page


def test_result_tables_and_definition_lists(report):
    _, page, _ = report
    alpha = page[page.index('id="study-alpha"') :]
    alpha = alpha[: alpha.index("</section>")]
    assert "<th scope='row'>n samples</th><td>279</td>" in alpha
    assert "<td>0.123457</td>" in alpha  # 6 significant digits
    assert "<td>yes</td>" in alpha
    assert "[1, 2.5, 3]" in alpha
    # list of dicts: union of keys as columns, missing cells shown as a dash
    assert "<th>shaper</th><th>duration_ms</th><th>hump</th>" in alpha
    assert "<dl><dt>name</dt><dd>highs</dd>" in alpha
    assert "<dt>tol</dt><dd>1e-09</dd>" in alpha
    assert "matrix" in alpha
    assert "<td>4</td>" in alpha
    assert 'href="alpha/profile.csv"' in alpha
    # reserved keys go to the header, not the results table
    assert "<th scope='row'>claims</th>" not in alpha
    assert "Alpha reproduction" in alpha


def test_header_has_versions_command_and_toc(report):
    _, page, _ = report
    header = page[: page.index("</header>")]
    assert re.search(r"Generated \d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", header)
    for dist in ("servoshape", "numpy", "scipy"):
        assert re.search(rf"{dist} \d+\.\d+", header), dist
    assert "servoshape reproduce all --out &lt;dir&gt;" in header
    toc = page[page.index('<nav class="toc"') : page.index("</nav>")]
    for name in ("alpha", "beta", "gamma", "delta"):
        assert f'href="#study-{name}"' in toc
        assert f'id="study-{name}"' in page


def test_caller_order_first_then_by_name(tmp_path):
    for name in ("zeta", "alpha", "mid"):
        _write(tmp_path / name, {"status": "ok"})
    order = ["zeta", "mid", "absent"]
    assert [n for n, _ in load_summaries(tmp_path, order=order)] == ["zeta", "mid", "alpha"]
    assert [n for n, _ in load_summaries(tmp_path)] == ["alpha", "mid", "zeta"]
    page = render_report(tmp_path, order=order)
    assert (
        page.index('id="study-zeta"')
        < page.index('id="study-mid"')
        < page.index('id="study-alpha"')
    )


def test_rebuild_is_atomic_and_replaces_the_page(tmp_path):
    _write(tmp_path / "one", {"status": "ok", "value": 1})
    first = build_report(tmp_path).read_text()
    _write(tmp_path / "two", {"status": "ok", "value": 2})
    second = build_report(tmp_path).read_text()
    assert 'id="study-two"' not in first
    assert 'id="study-two"' in second
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one", "report.html", "two"]


def test_empty_directory_and_bad_out_dir(tmp_path):
    page = build_report(tmp_path / "new").read_text()
    assert "No study results found" in page
    assert "No study recorded any claims" in page
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    with pytest.raises(ParameterError, match=r"out_dir must be a directory.*file\.txt"):
        build_report(afile)


def test_save_figure_is_deterministic_and_checks_input(tmp_path):
    fig, ax = new_figure(figsize=(2.0, 1.5))
    ax.plot([0, 1], [1, 0])
    a = save_figure(fig, tmp_path / "a.png", dpi=40).read_bytes()
    b = save_figure(fig, tmp_path / "sub" / "b.png", dpi=40).read_bytes()
    assert a == b
    assert a.startswith(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ParameterError, match=r"path must name a \.png file; got '.*x\.jpg'"):
        save_figure(fig, tmp_path / "x.jpg")
    with pytest.raises(ParameterError, match="fig must be a matplotlib Figure; got str"):
        save_figure("nope", tmp_path / "x.png")
    with pytest.raises(ParameterError, match="nrows must be an integer >= 1; got 0"):
        new_figure(0)
