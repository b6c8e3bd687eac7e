"""The project's own checks that are cheap enough for every test run, and the pins behind them.

``.ci/run`` runs ruff and mypy as their own steps in the locked environment
(``constraints/test.txt``) before the README's test command.  Here ruff runs
when the installed ruff is the pinned one (about a second); mypy (strict, about
a minute) only when ``SERVOSHAPE_MYPY=1`` asks for it.  The rest checks the
files that keep the test environment from drifting: the tool pins, the minimum
versions and the commands of the README and ``.ci/run``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# prefer the ruff installed next to this interpreter (the venv), then PATH
RUFF = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
CONSTRAINTS = ROOT / "constraints"
STATIC_TOOLS = ("ruff", "mypy")


def _run(*cmd: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)


def _norm(name: str) -> str:
    """PEP 503 normalised distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(path: Path) -> dict[str, str]:
    """``name == version`` lines of a constraints file (comments and blanks skipped)."""
    pins: dict[str, str] = {}
    for lineno, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        assert m, f"{path.name}:{lineno}: expected 'name==version', got {raw!r}"
        pins[_norm(m.group(1))] = m.group(2)
    return pins


def _pyproject() -> dict[str, object]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _requirements(groups: tuple[str, ...]) -> list[str]:
    """Requirement strings of ``dependencies`` and the named optional groups."""
    project = _pyproject()["project"]
    assert isinstance(project, dict)
    reqs = list(project["dependencies"])
    for g in groups:
        reqs += [r for r in project["optional-dependencies"][g] if not r.startswith("servoshape")]
    return reqs


def _lower_bounds() -> dict[str, str]:
    """``name -> X`` for every ``name>=X`` of the library (dependencies, conic, sweep)."""
    out: dict[str, str] = {}
    for req in _requirements(("conic", "sweep")):
        m = re.fullmatch(r"([A-Za-z0-9._-]+)(?:\[([a-z,]+)\])?>=([0-9][0-9.]*)", req)
        assert m, f"pyproject: every library requirement is 'name>=X'; got {req!r}"
        out[_norm(m.group(1))] = m.group(3)
        for extra in (m.group(2) or "").split(","):
            if extra:  # dask[distributed]: distributed is released with dask
                out[_norm(extra)] = m.group(3)
    return out


def _same_version(a: str, b: str) -> bool:
    """``1.26`` == ``1.26.0`` (release segments compared, trailing zeros ignored)."""

    def key(v: str) -> tuple[int, ...]:
        parts = [int(p) for p in v.split(".")]
        while parts and parts[-1] == 0:
            parts.pop()
        return tuple(parts)

    return key(a) == key(b)


# ----------------------------------------------------------------------------- the checks


@pytest.mark.skipif(RUFF is None, reason="ruff is not installed (pip install -e '.[test]')")
def test_ruff_lint_and_format():
    assert RUFF is not None
    pinned = _pins(CONSTRAINTS / "test.txt")["ruff"]
    got = _run(RUFF, "--version").stdout.split()[-1]
    if got != pinned:  # another ruff formats differently: only the pinned one is the rule
        pytest.skip(f"ruff {got} is not the pinned {pinned} (constraints/test.txt)")
    lint = _run(RUFF, "check", "src", "tests", "benchmarks")
    assert lint.returncode == 0, lint.stdout + lint.stderr
    fmt = _run(RUFF, "format", "--check", "src", "tests", "benchmarks")
    assert fmt.returncode == 0, fmt.stdout + fmt.stderr


@pytest.mark.skipif(
    os.environ.get("SERVOSHAPE_MYPY") != "1",
    reason="mypy runs as its own step of .ci/run; SERVOSHAPE_MYPY=1 runs it here",
)
def test_mypy_on_src():
    pytest.importorskip("mypy")
    res = _run(sys.executable, "-m", "mypy")
    assert res.returncode == 0, res.stdout + res.stderr


def test_static_tools_and_what_they_read_are_pinned():
    pins = _pins(CONSTRAINTS / "test.txt")
    # the test extra pins ruff and mypy itself, to the lock's versions
    extra = _requirements(("test",))
    for tool in STATIC_TOOLS:
        assert f"{tool}=={pins[tool]}" in extra, (tool, pins[tool], extra)
    # mypy reads numpy's own stubs (no types-* package is needed): locked too
    assert "numpy" in pins
    # everything the library and the test extra name is locked
    for req in _requirements(("conic", "sweep", "test")):
        name = _norm(re.split(r"[\[<>=!~; ]", req, maxsplit=1)[0])
        assert name in pins, f"constraints/test.txt does not pin {name} ({req})"


@pytest.mark.parametrize("lock", ["minimum.in", "minimum.txt"])
def test_minimum_lock_pins_the_pyproject_lower_bounds(lock: str):
    pins = _pins(CONSTRAINTS / lock)
    for name, low in _lower_bounds().items():
        assert name in pins, f"{lock} does not pin {name} (pyproject: >={low})"
        assert _same_version(pins[name], low), f"{lock}: {name}=={pins[name]}, pyproject >={low}"
    # the full lock resolves minimum.in exactly
    if lock == "minimum.txt":
        for name, v in _pins(CONSTRAINTS / "minimum.in").items():
            assert pins.get(name) == v, (name, v, pins.get(name))


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"Install and run the tests:\s*```bash\n(.+?)\n```", readme, flags=re.S)
    assert m, "README: no 'Install and run the tests:' block"
    steps = [s.strip() for s in m.group(1).split("&&")]
    install = [s for s in steps if s.startswith("pip install")]
    assert install == ['pip install -e ".[test]" -c constraints/test.txt'], steps
    assert steps[-1] == "python -m pytest -q", steps
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert install[0] in ci  # the locked environment ...
    assert ci.count(steps[-1]) >= 1  # ... and exactly the README's test command
    # ... and the suite again at the minimum versions (a chained, reported step)
    assert any('pip install -e ".[test]" -c constraints/minimum.txt' in line for line in ci)
