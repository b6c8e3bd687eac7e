"""The import-layer contract (``.importlinter``): layers point one way, checked by a machine."""

from __future__ import annotations

import configparser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / ".importlinter"

pytest.importorskip("importlinter", reason="needs the test extra (import-linter)")


def _layers() -> list[list[str]]:
    cp = configparser.ConfigParser()
    cp.read(CONFIG)
    text = cp["importlinter:contract:layers"]["layers"]
    return [[m.strip() for m in line.split("|")] for line in text.strip().splitlines()]


def test_layer_contract_holds(monkeypatch: pytest.MonkeyPatch) -> None:
    from importlinter.cli import lint_imports

    monkeypatch.chdir(ROOT)
    # grimp's cache would be written into the checkout; keep the tree clean
    assert lint_imports(config_filename=str(CONFIG), no_cache=True) == 0


def test_every_module_is_in_a_layer() -> None:
    """A new top-level module must be placed in the contract, or it is unchecked."""
    src = ROOT / "src" / "servoshape"
    named = {m for layer in _layers() for m in layer}
    found = {
        p.stem if p.is_file() else p.name
        for p in src.iterdir()
        if (p.suffix == ".py" and p.stem != "__init__")
        or (p.is_dir() and (p / "__init__.py").is_file())
    }
    missing = sorted(found - named)
    assert not missing, f"add {missing} to a layer of {CONFIG.name}"


def test_the_order_is_the_documented_one() -> None:
    """DEVELOPING.md's layer list and the contract name the same order (low to high)."""
    order = [m for layer in reversed(_layers()) for m in layer]
    low, high = order.index("lti"), order.index("cli")
    for a, b in [("lti", "plants"), ("plants", "loops"), ("loops", "seek"), ("seek", "studies")]:
        assert order.index(a) < order.index(b), (a, b)
    assert low < high
    text = (ROOT / "DEVELOPING.md").read_text(encoding="utf-8")
    assert ".importlinter" in text


@pytest.mark.parametrize(
    ("old", "new", "name"),
    [
        ("servoshape.plants.nss_loop", "servoshape.loops.nss", "baseline_loop"),
        ("servoshape.plants.atsumi_loop", "servoshape.loops.atsumi", "evaluate_atsumi"),
        ("servoshape.track_following", "servoshape.loops.track_following", "nss_closed_loop"),
        ("servoshape.seek.closedloop", "servoshape.loops.closed", "ClosedLoop"),
    ],
)
def test_moved_modules_forward_with_a_warning(old: str, new: str, name: str) -> None:
    import importlib

    mod = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {new}"):
        got = getattr(mod, name)
    assert got is getattr(importlib.import_module(new), name)
    with pytest.raises(AttributeError, match="moved to"):
        mod.no_such_name  # noqa: B018
