"""Bad input for every command: one line naming the parameter or file, exit 2, nothing left.

Table-driven cases (per command: NaN/inf/huge/negative/zero numbers, missing,
empty, truncated, non-UTF-8 and malformed files, read-only and existing-
directory outputs) and hypothesis-driven ones call ``servoshape.cli.main``
in-process; a few subprocess tests cover signals and the C locale.  Every
case asserts: exit status 2 (not 0, not the internal-error 1), exactly one
line on stderr starting with ``error:`` and naming the parameter or file, no
traceback, no output file left in the working directory.

A case whose failure belongs to a module another engineer owns is marked
``xfail(strict=False, reason="owner: <module>")``.
"""

from __future__ import annotations

import errno
import json
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from servoshape.budget import budget
from servoshape.cli import app, main

SRC = Path(__file__).parents[1] / "src"
NAN, INF = "nan", "inf"
BAD_POSITIVE = [NAN, INF, "-inf", "-1", "0"]


def _commands() -> set[str]:
    def walk(group: Any, prefix: tuple[str, ...] = ()) -> Iterator[str]:
        for name, cmd in group.commands.items():
            if hasattr(cmd, "commands"):
                yield from walk(cmd, (*prefix, name))
            else:
                yield " ".join((*prefix, name))

    return set(walk(typer.main.get_command(app)))


# ---------------------------------------------------------------- fixtures and helpers


@pytest.fixture(autouse=True)
def _guarded(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[None]:
    """Small budgets and an address-space cap: a bad input cannot take the machine down."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SERVOSHAPE_DEBUG", "")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    vm = _vm_bytes()
    cap = vm + 3 * 1024**3 if vm else resource.RLIM_INFINITY
    if cap != resource.RLIM_INFINITY and (hard == resource.RLIM_INFINITY or cap < hard):
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        with budget(memory=512 * 1024**2, samples=2**22, tasks=10_000):
            yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _vm_bytes() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    except OSError:  # pragma: no cover - not Linux
        return 0
    return 0


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_refused(rc: int, err: str, names: list[str], before: set[str], root: Path) -> None:
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith("error:"), err
    assert rc == 2, err
    assert any(n in err for n in names), f"none of {names} in {err!r}"
    assert _files(root) == before, "an output file or temporary was left behind"


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A closed-loop model JSON (r -> y, u) of a delayed double integrator with a PD loop."""
    from servoshape.lti import DiscreteModel
    from servoshape.seek import ClosedLoop

    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    loop = ClosedLoop.from_plant(G, C, references="r1")
    data = loop.model.select(outputs=[0, 1]).to_dict()
    data["inputs"], data["outputs"] = ["r"], ["y", "u"]
    path = tmp_path_factory.mktemp("inputs") / "loop.json"
    path.write_text(json.dumps(data))
    return path


@pytest.fixture(scope="module")
def step_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from servoshape.ident import step_response
    from servoshape.lti import DiscreteModel

    G = DiscreteModel([[0.9, 0.2], [-0.2, 0.9]], [[1.0], [0.0]], [[1.0, 0.5]], [[0.0]], 1e-3)
    y = step_response(G, 80)
    path = tmp_path_factory.mktemp("inputs") / "step.csv"
    path.write_text("k,y\n" + "".join(f"{k},{float(v)!r}\n" for k, v in enumerate(y[:, 0])))
    return path


# Known failures by case id, each with the module that owns it and whether to run it
# (a case that would allocate without bound is not run).  Empty: every case must pass.
OWNER: dict[str, tuple[str, bool]] = {}


def _case(cid: str, argv: list[str], names: list[str]) -> Any:
    marks = []
    if cid in OWNER:
        owner, run = OWNER[cid]
        marks.append(pytest.mark.xfail(strict=False, run=run, reason=f"owner: {owner}"))
    return pytest.param(argv, names, id=cid, marks=marks)


PROFILE = ["profile", "--distance", "100", "--a-max", "1", "--v-max", "2", "--gain", "1"]
SEEK_M = ["seek", "--model", "{model}", "--target", "10", "--settle-band", "0.2", "--u-max", "1"]
TABLE_M = ["seek-table", "--model", "{model}", "--lengths", "1,5", "--settle-band", "0.2"]
TABLE_M += ["--u-max", "1", "--horizon", "60", "--control-horizon", "20"]
SEEK_K = [*SEEK_M, "--k-star", "30", "--horizon", "60", "--control-horizon", "20"]


def _with(base: list[str], opt: str, value: str) -> list[str]:
    """``base`` with ``opt`` set to ``value`` (replacing it if present)."""
    argv = list(base)
    if opt in argv:
        argv[argv.index(opt) + 1] = value
    else:
        argv += [opt, value]
    return argv


def _numeric_cases() -> list[Any]:
    cases: list[Any] = []

    def add(cmd: str, base: list[str], opt: str, values: list[str], *more: str) -> None:
        for v in values:
            names = [opt, opt.lstrip("-").replace("-", "_"), *more]
            cases.append(_case(f"{cmd}{opt}={v}", _with(base, opt, v), names))

    for opt in ("--distance", "--a-max", "--v-max", "--gain", "--dt", "--decel-max"):
        add("profile", PROFILE, opt, BAD_POSITIVE if opt != "--distance" else [NAN, INF, "-inf"])
    add("profile", PROFILE, "--distance", ["1e300"])
    add("profile", PROFILE, "--a-max", ["1e-300"])
    add("profile", PROFILE, "--v-max", ["1e-300"])
    add("simulate", ["simulate", "nss-v1"], "--revolutions", ["-1", "0", "3", "10000000000", "1e9"])
    for opt in ("--target",):
        # a huge target is a valid number whose seek is infeasible: exit 2, the reason
        add("seek", SEEK_K, opt, [NAN, INF, "-inf", "1e300"], "seek infeasible")
    for opt in ("--settle-band", "--u-max"):
        add("seek", SEEK_K, opt, BAD_POSITIVE)
    for opt in ("--du-max", "--r-max", "--dr-max"):
        add("seek", SEEK_K, opt, [NAN, "-1", "0"])
    for opt in ("--horizon", "--control-horizon", "--k-star"):
        add("seek", SEEK_K, opt, ["-1", "0", "1000000000"], "seek infeasible", "k*=")
    add("seek-table", TABLE_M, "--lengths", [NAN, "1,inf", "1e300", "1..1e12", ""], "length")
    for opt in ("--settle-band", "--u-max"):
        add("seek-table", TABLE_M, opt, BAD_POSITIVE)
    for opt in ("--horizon", "--control-horizon"):
        add("seek-table", TABLE_M, opt, ["-1", "0", "1000000000"])
    loop = ["loopshape", "--band", "880", "--alpha", "0.9", "--delay", "3"]
    add("loopshape", loop, "--band", [*BAD_POSITIVE, "1e300"])
    add("loopshape", loop, "--alpha", [NAN, INF, "-1", "1", "1.5"])
    add("loopshape", loop, "--delay", ["-1", "100000"])
    add("loopshape", loop, "--fs", BAD_POSITIVE)
    add("loopshape", loop, "--gain", [NAN, INF])
    cmp = ["compare", "--plant", "zhou2005", "--distance", "2e4", "--quick", "--no-variants"]
    add("compare", cmp, "--distance", [NAN, INF, "1e300", "0"])
    add("compare", cmp, "--settle-band", [NAN, "0", "-1"])
    pop = ["population", "zhou2005", "--distance", "200", "--design", "2", "--verify", "2"]
    pop += ["--workers", "1"]
    add("population", pop, "--distance", [NAN, INF, "0", "1e300"], "target", "control_horizon")
    add("population", pop, "--settle-band", [NAN, "0", "-1"])
    add("population", pop, "--freq-scatter", [NAN, "-0.1", "1.5"], "freq_spread")
    add("population", pop, "--damping-scatter", [NAN, "1"], "zeta_spread")
    add("population", pop, "--design", ["0", "-1", "1000000000"], "n_design")
    add("population", pop, "--verify", ["0", "1000000000"], "n_verify")
    add("population", pop, "--margin", [NAN, "1", "-0.1"])
    add("population", pop, "--workers", ["0"])
    add("population", pop, "--bound-tuples", ["-1"])
    ident = ["identify", "{step}", "--dt", "1e-3", "--out", "m.json"]
    add("identify", ident, "--dt", [NAN, INF, "-1"])
    add("identify", ident, "--step", [NAN, INF, "0"])
    add("identify", ident, "--order", ["0", "-1", "1000000"])
    add("identify", ident, "--max-order", ["0", "1000000"])
    add("identify", ident, "--pre", ["-1", "1000000"])
    add("shaper", ["shaper", "zv:1000:0.1"], "--dt", BAD_POSITIVE)
    # extreme magnitudes of valid-looking numbers: refused up front, naming the option
    add("profile", PROFILE, "--dt", ["1e300", "1e-300"])
    add("plant export", ["plant", "export", "nss-v1"], "--dt", ["1e300", "1e-300"])
    add("loopshape", loop, "--alpha", ["1e-300"])
    add("loopshape", loop, "--fs", ["1e300"])
    add("loopshape", loop, "--min-gain-margin", [NAN, INF])
    add("loopshape", loop, "--fs", ["26.4"], "--band")  # kHz for Hz: the band is above Nyquist
    add("loopshape", [*loop, "--plant", "nss-v1"], "--fs", ["26.4", "13200"])  # not the plant's
    add("identify", ident, "--step", ["1e-300", "1e300"])
    add("compare", cmp, "--settle-band", ["1e300", "2e4"])
    # seeds: non-negative and below 2**32 (population also uses seed + 1, seed + 2)
    add("simulate", ["simulate", "nss-v1", "--revolutions", "5"], "--seed", ["-1", "4294967296"])
    add("population", pop, "--seed", ["-1", "4294967294"])
    # a settle band as wide as the seek (given, or the plant's default): nothing to settle
    add("population", pop, "--distance", ["1e-300", "0.05"])
    add("population", pop, "--settle-band", ["1e300", "200"])
    rep = ["report", "--plant", "zhou2005", "--out", "rep", "--quick", "--distance", "10"]
    add("report", rep, "--settle-band", ["1e300", "10"])
    add("report", rep, "--distance", ["1e-300"])
    add("plant export", ["plant", "export", "nss-v1"], "--dt", BAD_POSITIVE)
    add("plant export", ["plant", "export", "nss-v1"], "--variant", ["-1", "99"])
    add("plant show", ["plant", "show", "nss-v1"], "--variant", ["-1", "99"])
    for spec in (
        "zv:nan:0.1",
        "zv:inf:0.1",
        "zv:-5:0.1",
        "zv:0:0.1",
        "zv:1000:-0.1",
        "zv:1000:1.5",
        "zv:1e-300:0.1",
        "zv:1e300:0.1",
        "neg:974:1.2",
        "neg:974:nan",
        "nope:1000:0.1",
        "zv:1000",
        "",
    ):
        cases.append(
            _case(
                f"shaper spec={spec}",
                ["shaper", spec, "--dt", "1e-4"],
                ["spec", "shaper", spec, "freq", "zeta", "Nyquist"],
            )
        )
    for cmd, argv in (
        ("simulate", ["simulate", "nss-v9"]),
        ("simulate", ["simulate", "zhou2005"]),
        ("plant show", ["plant", "show", "nope"]),
        (
            "seek",
            ["seek", "--plant", "nope", "--target", "1", "--settle-band", "0.1", "--min-time"],
        ),
        ("reproduce", ["reproduce", "nope", "--out", "r"]),
    ):
        cases.append(_case(f"{cmd} name={argv[-1]}", argv, ["nope", "nss-v9", "zhou2005", "plant"]))
    return cases


def _fill(argv: list[str], paths: dict[str, Path]) -> list[str]:
    return [a.format(**{k: str(v) for k, v in paths.items()}) for a in argv]


@pytest.mark.parametrize(("argv", "names"), _numeric_cases())
def test_bad_numbers_and_names(
    argv: list[str],
    names: list[str],
    tmp_path: Path,
    model_file: Path,
    step_file: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = _fill(argv, {"model": model_file, "step": step_file})
    before = _files(tmp_path)
    rc, _, err = _run(argv, capsys)
    _assert_refused(rc, err, names, before, tmp_path)


def test_every_command_is_covered() -> None:
    covered = {c.values[0][0] for c in _numeric_cases()} | {
        " ".join(c.values[0][:2]) for c in _numeric_cases()
    }
    covered |= {c[0] for c in _FILE_COMMANDS}
    missing = {c for c in _commands() if c not in covered and c != "plants"}
    assert not missing, f"no bad-input case for {sorted(missing)}"


# ---------------------------------------------------------------- input files

_NON_UTF8 = b"a = 1\n# caf\xe9\n"
_FILE_KINDS: dict[str, bytes | None] = {
    "missing": None,
    "empty": b"",
    "non_utf8": _NON_UTF8,
    "truncated": b'{"A": [[1.0, 0.5], [0.0',
    "garbage": b"\x00\x01\x02 not a file of this kind \n",
}

# (command, argv with {file})
_FILE_COMMANDS: list[tuple[str, list[str]]] = [
    ("identify", ["identify", "{file}", "--dt", "1e-3", "--out", "m.json"]),
    (
        "seek",
        ["seek", "--model", "{file}", "--target", "1", "--settle-band", "0.1", "--k-star", "5"],
    ),
    ("seek-table", ["seek-table", "--model", "{file}", "--lengths", "1", "--settle-band", "0.1"]),
    ("sweep", ["sweep", "{file}", "--out", "store"]),
    ("sweep-status", ["sweep-status", "{file}"]),
    ("sweep-export", ["sweep-export", "{file}", "--out", "t.csv"]),
    ("plant show", ["plant", "show", "{file}"]),
    ("compare", ["compare", "--plant", "{file}", "--distance", "2e4", "--quick"]),
    ("loopshape", ["loopshape", "--plant", "{file}", "--band", "880"]),
    ("plant fit", ["plant", "fit", "{file}", "--dt", "5e-5", "--out", "p.toml"]),
    ("report", ["report", "--plant", "{file}", "--out", "rep"]),
]


def _file_cases() -> list[Any]:
    out = []
    for cmd, argv in _FILE_COMMANDS:
        for kind in _FILE_KINDS:
            ext = (
                ".csv"
                if cmd in ("identify", "plant fit")
                else (".toml" if cmd == "sweep" else ".json")
            )
            out.append(_case(f"{cmd} {kind}", [*argv, f"@{kind}{ext}"], []))
    return out


def _make(tmp_path: Path, marker: str) -> Path:
    kind, ext = marker[1:].split(".", 1)
    path = tmp_path / f"in_{kind}.{ext}"
    content = _FILE_KINDS[kind]
    if content is not None:
        path.write_bytes(content)
    return path


@pytest.mark.parametrize(("argv", "names"), _file_cases())
def test_bad_input_files(
    argv: list[str], names: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _make(tmp_path, argv[-1])
    argv = [a.replace("{file}", str(path)) for a in argv[:-1]]
    before = _files(tmp_path)
    rc, _, err = _run(argv, capsys)
    _assert_refused(rc, err, [str(path), path.name], before, tmp_path)


@pytest.mark.parametrize("kind", ["missing", "non_utf8", "garbage", "dir"])
@pytest.mark.parametrize("cmd", [*sorted(_commands() - {"plants"}), "plants"])
def test_bad_config_file_for_every_command(
    cmd: str, kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if kind == "dir":
        path = tmp_path / "cfg.toml"
        path.mkdir()
    else:
        path = _make(tmp_path, f"@{kind}.toml")
    argv = [*cmd.split(), "--config", str(path)]
    # positional arguments so that the command gets as far as reading the config
    positional = {
        "simulate": ["nss-v1"],
        "shaper": ["zv:1000:0.1"],
        "identify": ["x.csv"],
        "reproduce": ["zhou2005"],
        "sweep": ["x.toml"],
        "sweep-status": ["store"],
        "sweep-export": ["store"],
        "plant show": ["nss-v1"],
        "plant export": ["nss-v1"],
        "seek": ["--target", "1", "--settle-band", "0.1"],
        "plant fit": ["x.csv"],
        "seek-table": ["--lengths", "1", "--settle-band", "0.1"],
        "population": ["zhou2005"],
    }
    argv[len(cmd.split()) : len(cmd.split())] = positional.get(cmd, [])
    before = _files(tmp_path)
    rc, _, err = _run(argv, capsys)
    if cmd == "plants" and rc == 2 and "No such option" in err:
        pytest.skip("plants takes no --config")  # pragma: no cover
    _assert_refused(rc, err, [str(path), "--config"], before, tmp_path)


# ---------------------------------------------------------------- outputs


def _outputs() -> list[Any]:
    shaper = ["shaper", "zv:1000:0.1", "--dt", "1e-4"]
    ident = ["identify", "{step}", "--dt", "1e-3", "--out", "m.json"]
    loop = ["loopshape", "--band", "880", "--alpha", "0.9", "--delay", "3"]
    rows: list[tuple[str, list[str], str, str]] = [
        ("profile --out", PROFILE, "--out", "json"),
        ("shaper --out", shaper, "--out", "json"),
        ("shaper --plot", shaper, "--plot", "png"),
        ("identify --out", ident, "--out", "json"),
        ("identify --plot", ident, "--plot", "png"),
        ("loopshape --out", loop, "--out", "json"),
        ("loopshape --plot", loop, "--plot", "dir"),  # a directory of PNGs
        ("plant show --out", ["plant", "show", "nss-v1"], "--out", "dir"),
        ("seek-table --out", TABLE_M, "--out", "csv"),
    ]
    out = []
    for cid, argv, opt, suffix in rows:
        taken = "exists_file" if suffix == "dir" else "exists_dir"
        for kind in (taken, "read_only", "full_disk", "parent_is_file"):
            out.append(_case(f"{cid} {kind}", [*argv, opt, f"@{kind}.{suffix}"], []))
    return out


@pytest.mark.parametrize(("argv", "names"), _outputs())
def test_unwritable_outputs_leave_nothing(
    argv: list[str],
    names: list[str],
    tmp_path: Path,
    model_file: Path,
    step_file: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    kind, suffix = argv[-1][1:].split(".", 1)
    argv = _fill(argv[:-1], {"model": model_file, "step": step_file})
    ro = tmp_path / "ro"
    ro.mkdir()
    if kind == "exists_dir":
        target = tmp_path / f"taken.{suffix}"
        target.mkdir()
    elif kind == "exists_file":  # a file where the command wants a directory
        target = tmp_path / "taken"
        target.write_text("x")
    elif kind == "read_only":
        target = ro / f"x.{suffix}"
        real = tempfile.mkstemp

        def mkstemp(*args: Any, **kwargs: Any) -> tuple[int, str]:
            if str(kwargs.get("dir", "")).startswith(str(ro)):  # read-only, even for root
                raise PermissionError(errno.EACCES, "Permission denied", str(ro))
            return real(*args, **kwargs)  # type: ignore[no-any-return]

        monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    elif kind == "full_disk":
        target = ro / f"x.{suffix}"
        real_fdopen = os.fdopen

        class Full:
            def __init__(self, fh: Any) -> None:
                self._fh = fh

            def write(self, data: Any) -> int:
                raise OSError(errno.ENOSPC, "No space left on device")

            def __getattr__(self, name: str) -> Any:
                return getattr(self._fh, name)

            def __enter__(self) -> Full:
                return self

            def __exit__(self, *exc: object) -> None:
                self._fh.close()

        def fdopen(fd: int, *args: Any, **kwargs: Any) -> Any:
            return Full(real_fdopen(fd, *args, **kwargs))

        monkeypatch.setattr(os, "fdopen", fdopen)
    else:  # a parent that is a file
        (tmp_path / "afile").write_text("x")
        target = tmp_path / "afile" / f"x.{suffix}"
    argv = [*argv, str(target)]  # argv ends with the option name
    before = _files(tmp_path)
    rc, _, err = _run(argv, capsys)
    # a full disk fails on whichever output is written first
    names = [str(target), "no space left"] if kind == "full_disk" else [str(target)]
    _assert_refused(rc, err, names, before, tmp_path)


# ---------------------------------------------------------------- exit status of results


def test_infeasible_seek_exits_2_with_json_and_prints_status(
    model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = _fill(_with(SEEK_K, "--k-star", "3"), {"model": model_file})
    before = _files(tmp_path)
    for extra in ([], ["--json"]):
        rc, out, err = _run([*argv, *extra, "--out", "o"], capsys)
        assert rc == 2
        assert len(err.strip().splitlines()) == 1
        assert err.startswith("error: seek infeasible")
        if extra:
            data = json.loads(out)
            assert data["feasible"] is False
            assert data["status"]
    assert _files(tmp_path) == before


def test_exit_codes_are_documented(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for code in ("0 success", "2 bad input", "1 internal error", "130", "143"):
        assert code in text


# ---------------------------------------------------------------- hypothesis


_bad_floats = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0]),
    st.floats(max_value=-1e-300, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=12, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    opt=st.sampled_from(["--a-max", "--v-max", "--gain", "--dt"]),
    value=_bad_floats,
)
def test_profile_refuses_any_non_positive_or_non_finite_limit(
    opt: str, value: float, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    before = _files(tmp_path)
    rc, _, err = _run(_with(PROFILE, opt, repr(value)), capsys)
    _assert_refused(rc, err, [opt, opt.lstrip("-").replace("-", "_")], before, tmp_path)


@settings(max_examples=12, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    kind=st.sampled_from(["zv", "zvd", "ei", "mzv"]),
    freq=st.one_of(_bad_floats, st.floats(min_value=1e10, max_value=1e300)),
    zeta=st.floats(min_value=0.0, max_value=0.5),
)
def test_shaper_refuses_bad_frequencies(
    kind: str, freq: float, zeta: float, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    before = _files(tmp_path)
    rc, _, err = _run(["shaper", f"{kind}:{freq!r}:{zeta!r}", "--dt", "1e-4"], capsys)
    _assert_refused(rc, err, ["freq", "spec", "shaper", "Nyquist", "frequency"], before, tmp_path)


@settings(max_examples=15, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    rows=st.lists(
        st.lists(
            st.one_of(
                st.floats(allow_nan=True, allow_infinity=True).map(repr),
                st.text(alphabet="0123456789.e-+x ,#", max_size=6),
            ),
            min_size=0,
            max_size=3,
        ),
        max_size=12,
    )
)
def test_identify_never_crashes_on_arbitrary_csv(
    rows: list[list[str]], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    csv = tmp_path / "h.csv"
    csv.write_text("\n".join(",".join(r) for r in [["y", "u"], *rows]) + "\n")
    out = tmp_path / "m.json"
    out.unlink(missing_ok=True)
    rc, _, err = _run(["identify", str(csv), "--dt", "1e-3", "--out", str(out)], capsys)
    assert "Traceback" not in err
    if rc != 0:
        assert rc == 2, err
        assert len(err.strip().splitlines()) == 1
        assert not out.exists()


# ---------------------------------------------------------------- public functions stay finite


@settings(max_examples=40, deadline=None)
@given(
    distance=st.floats(min_value=0.5, max_value=2000.0),
    a_max=st.floats(min_value=0.05, max_value=5.0),
    v_max=st.floats(min_value=0.5, max_value=50.0),
    gain=st.floats(min_value=0.1, max_value=10.0),
)
def test_profile_is_finite_for_finite_valid_input(
    distance: float, a_max: float, v_max: float, gain: float
) -> None:
    from servoshape import time_optimal_profile

    p = time_optimal_profile(distance, a_max, v_max, gain=gain)
    for name in ("u", "position", "velocity"):
        arr = np.asarray(getattr(p, name, np.zeros(1)), dtype=float)
        assert np.all(np.isfinite(arr)), name
    assert math.isfinite(p.final_position)


@settings(max_examples=40, deadline=None)
@given(
    kind=st.sampled_from(["zv", "zvd", "zvdd", "mzv", "ei", "negative", "oatf"]),
    freq=st.floats(min_value=50.0, max_value=4000.0),
    zeta=st.floats(min_value=0.0, max_value=0.3),
)
def test_shaper_design_is_finite_for_finite_valid_input(
    kind: str, freq: float, zeta: float
) -> None:
    import servoshape

    f = getattr(servoshape, kind)(freq, zeta, dt=1e-5)
    assert np.all(np.isfinite(f.taps))
    assert abs(float(np.sum(f.taps)) - 1.0) < 1e-6  # unit DC gain


@settings(max_examples=40, deadline=None)
@given(
    y=st.lists(st.floats(min_value=-1e6, max_value=1e6), min_size=4, max_size=200),
    target=st.floats(min_value=-1e6, max_value=1e6),
    eps=st.floats(min_value=1e-6, max_value=1e6),
)
def test_metrics_are_finite_for_finite_valid_input(
    y: list[float], target: float, eps: float
) -> None:
    from servoshape import overshoot, residual_pp, sigma3
    from servoshape.metrics import NEVER, settle_indices

    # settle_time's record-length answer for "never" is deprecated; the kernel's is NEVER
    k = int(settle_indices(y, target, eps))
    assert k == NEVER or 0 <= k < len(y)
    assert math.isfinite(overshoot(y, target))
    assert math.isfinite(residual_pp(y, len(y) // 2))
    assert math.isfinite(sigma3(y))


@settings(max_examples=30, deadline=None)
@given(
    poles=st.lists(st.floats(min_value=-0.99, max_value=0.99), min_size=1, max_size=4),
    u=st.lists(st.floats(min_value=-1e3, max_value=1e3), min_size=1, max_size=100),
)
def test_sim_is_finite_for_stable_models(poles: list[float], u: list[float]) -> None:
    from servoshape import DiscreteModel, simulate, simulate_many

    n = len(poles)
    G = DiscreteModel(np.diag(poles), np.ones((n, 1)), np.ones((1, n)), [[0.5]], 1e-4)
    assert np.all(np.isfinite(simulate(G, u)))
    assert np.all(np.isfinite(simulate_many([G, G], u)))


def test_simulate_many_refuses_mixed_sample_periods() -> None:
    from servoshape import DimensionError, DiscreteModel, simulate_many

    a = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 5e-5)
    b = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 1e-4)
    with pytest.raises(DimensionError, match=r"one sample period.*5e-05, 0.0001"):
        simulate_many([a, b], [1.0, 0.0])


# ---------------------------------------------------------------- subprocesses: signals, locale


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LC_", "LANG", "PYTHONIO"))}
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
)
def test_signal_ends_with_one_line_and_its_exit_code(
    sig: int, code: int, word: str, tmp_path: Path
) -> None:
    # a command that blocks until the signal: simulate, with a plant lookup that sleeps
    script = (
        "import sys, time\n"
        "import servoshape.cli as cli\n"
        "import servoshape.plants\n"
        "def slow(*a, **k):\n"
        "    print('ready', flush=True)\n"
        "    time.sleep(60)\n"
        "servoshape.plants.get_plant = slow\n"
        "servoshape.plants.resolve_plant = slow\n"
        "sys.exit(cli.main(['simulate', 'nss-v1']))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "ready"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip() == word
    assert "Traceback" not in err


@pytest.mark.parametrize("utf8", ["1", "0"])
def test_c_locale_output_works(utf8: str, tmp_path: Path) -> None:
    # LC_ALL=C, PYTHONIOENCODING unset; PYTHONUTF8=0 makes the streams ASCII
    env = _env(LC_ALL="C", PYTHONUTF8=utf8)
    args = ["seek", "--plant", "boettcher2012", "--target", "10", "--settle-band", "0.1"]
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from servoshape.cli import main; sys.exit(main())",
            *args,
            "--min-time",
        ],
        capture_output=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
        check=False,
    )
    err = proc.stderr.decode("utf-8", "replace")
    assert proc.returncode == 0, err
    assert "UnicodeEncodeError" not in err
    text = proc.stdout.decode("utf-8" if utf8 == "1" else "ascii")
    assert "band" in text
    assert ("±" in text) if utf8 == "1" else ("+-" in text)


# ---------------------------------------------------------------- values near the float range


def test_identify_data_near_the_float_range_is_refused_naming_the_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = tmp_path / "big.csv"
    csv.write_text("k,y\n" + "".join(f"{k},{1e300 * (1 - 0.5**k)!r}\n" for k in range(50)))
    before = _files(tmp_path)
    rc, _, err = _run(["identify", str(csv), "--dt", "1e-3", "--out", "m.json"], capsys)
    _assert_refused(rc, err, ["y / step"], before, tmp_path)
    assert "peaks at 1e+300" in err


def test_identify_scaled_data_identify_the_same_model(
    tmp_path: Path, step_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the same step response in units 1e120 larger: the same poles (no overflow in the scaling)
    rows = step_file.read_text().splitlines()[1:]
    big = tmp_path / "big.csv"
    big.write_text(
        "k,y\n" + "".join(f"{r.split(',')[0]},{float(r.split(',')[1]) * 1e120!r}\n" for r in rows)
    )
    out = {}
    for name, path in (("small", step_file), ("big", big)):
        rc, text, err = _run(
            ["identify", str(path), "--dt", "1e-3", "--out", f"{name}.json", "--json"], capsys
        )
        assert rc == 0, err
        out[name] = json.loads(text)
    assert out["big"]["order"] == out["small"]["order"]
    np.testing.assert_allclose(out["big"]["fit_pct"]["y"], out["small"]["fit_pct"]["y"], atol=1e-6)


# ---------------------------------------------------------------- unit and file-kind mix-ups


@pytest.mark.parametrize(
    ("name", "content", "expect"),
    [
        ("plant.txt", '[plant]\nname = "x"\n', "plant.toml"),
        ("plant.csv", '{"name": "x"}', "plant.json"),
        ("frf.csv", "f,mag_db,phase_deg\n100,0,0\n", "is a table, not a plant file"),
    ],
)
@pytest.mark.parametrize("cmd", [["plant", "show"], ["plant", "export"]])
def test_plant_file_under_a_table_extension_is_named(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    name: str,
    content: str,
    expect: str,
    cmd: list[str],
) -> None:
    path = tmp_path / name
    path.write_text(content)
    before = _files(tmp_path)
    rc, _, err = _run([*cmd, str(path)], capsys)
    _assert_refused(rc, err, [str(path)], before, tmp_path)
    assert expect in err
    assert "rename it to" in err or "table" in expect


# ---------------------------------------------------------------- files written on failure


_FAILED = [
    pytest.param(
        [
            "loopshape",
            "--plant",
            "nss-v1",
            "--band",
            "1900",
            "--band",
            "2300",
            "--band",
            "2700",
            "--alpha",
            "0.93",
            "--gain",
            "1.0",
            "--delay",
            "3",
            "--out",
            "q3.h",
            "--plot",
            "figs",
        ],
        "unstable",
        id="loopshape-unstable",
    ),
    pytest.param(
        [
            *SEEK_K[:-6],
            "--k-star",
            "3",
            "--horizon",
            "60",
            "--control-horizon",
            "20",
            "--out",
            "seek",
        ],
        "seek infeasible",
        id="seek-infeasible",
    ),
    pytest.param(
        [
            "seek-table",
            "--model",
            "{model}",
            "--lengths",
            "1,500",
            "--settle-band",
            "0.2",
            "--u-max",
            "1e-6",
            "--horizon",
            "60",
            "--control-horizon",
            "20",
            "--out",
            "t.h",
        ],
        "",
        id="seek-table-infeasible",
    ),
]


@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["human", "json"])
@pytest.mark.parametrize(("argv", "word"), _FAILED)
def test_a_failed_result_writes_no_file(
    argv: list[str],
    word: str,
    json_flag: list[str],
    tmp_path: Path,
    model_file: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = _fill(argv, {"model": model_file})
    before = _files(tmp_path)
    rc, _, err = _run([*argv, *json_flag], capsys)
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("error:")
    assert word in err
    assert _files(tmp_path) == before, "a failed result left a file"


def test_every_file_of_a_failed_command_is_dropped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the class: whatever a command writes through servoshape._io before it calls its
    # result failed is staged and dropped -- even writes the command itself did not guard
    from servoshape._io import atomic_write_text, output_set, write_json
    from servoshape.cli import _profile
    from servoshape.cli._common import emit

    def failing(data: Any, as_json: bool, human: Any = None, **kw: Any) -> None:
        write_json(tmp_path / "a.json", {"a": 1})
        atomic_write_text(tmp_path / "sub" / "b.txt", "b")
        with output_set() as files:  # a nested set joins the command's
            files.write_text(tmp_path / "c.txt", "c")
        emit(data, as_json, None, ok=False, failure="the result failed (test)")

    monkeypatch.setattr(_profile, "emit", failing)
    before = _files(tmp_path)
    rc, _, err = _run(PROFILE, capsys)
    assert rc == 2
    assert err.strip() == "error: the result failed (test)"
    assert _files(tmp_path) == before


def test_files_of_a_successful_command_are_committed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = _run([*PROFILE, "--out", "u.csv"], capsys)
    assert rc == 0, err
    assert "u,position,velocity" in (tmp_path / "u.csv").read_text().splitlines()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------- stdout write errors


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize(
    "argv",
    [
        ["plants", "--json"],
        ["plants"],
        ["plant", "export", "nss-v1", "--json"],
        ["shaper", "zv:1000:0.1", "--dt", "1e-4"],
    ],
    ids=["plants-json", "plants-table", "plant-export", "shaper"],
)
def test_a_full_stdout_is_one_line_and_exit_2(argv: list[str], tmp_path: Path) -> None:
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from servoshape.cli import main; sys.exit(main())",
                *argv,
            ],
            stdout=full,
            stderr=subprocess.PIPE,
            env=_env(),
            cwd=tmp_path,
            timeout=120,
            check=False,
        )
    err = proc.stderr.decode()
    assert proc.returncode == 2, err
    assert err.strip().splitlines() == [
        "error: cannot write 'standard output': no space left on the device; "
        "free space or write elsewhere"
    ]


def test_a_closed_pipe_on_stdout_is_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    class Closed:
        encoding = "utf-8"

        def write(self, text: str) -> int:
            raise BrokenPipeError(errno.EPIPE, "Broken pipe")

        def flush(self) -> None:
            raise BrokenPipeError(errno.EPIPE, "Broken pipe")

        def fileno(self) -> int:
            raise ValueError("no descriptor")

    monkeypatch.setattr(sys, "stdout", Closed())
    rc = main(["plants", "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip().startswith(
        "error: cannot write standard output: the reading end of the pipe"
    )


@pytest.mark.parametrize("cmd", ["compare", "population", "report"])
def test_settle_band_help_states_the_plant_default(cmd: str) -> None:
    command = typer.main.get_command(app).commands[cmd]  # type: ignore[attr-defined]
    (opt,) = [p for p in command.params if "--settle-band" in p.opts]
    assert opt.default is None
    assert "default: the plant's [seek] settings" in " ".join(opt.help.split())


def test_compare_uses_the_plant_settle_band(capsys: pytest.CaptureFixture[str]) -> None:
    from servoshape.plants import resolve_plant

    argv = ["compare", "--plant", "zhou2005", "--distance", "2e4", "--quick", "--no-variants"]
    rc, out, err = _run([*argv, "--json"], capsys)
    assert rc == 0, err
    band = resolve_plant("zhou2005").seek_defaults.settle_band
    assert json.loads(out)["settle_band"] == band
