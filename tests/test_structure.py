"""Structure kept by a machine: no settle rule and no 3 sigma outside ``metrics``.

DEVELOPING.md's "one definition per concept" (issue 18): settling is
``metrics.settle_indices`` / ``in_band`` (edge tolerance ``SETTLE_RTOL``), 3
sigma is ``metrics.sigma3``.  An AST scan of ``src/servoshape`` finds code
that re-implements either:

* a band test: a comparison with ``abs(a - b)`` (builtin, ``np.abs``,
  ``np.fabs``, ``np.absolute``) on one side and a band half-width (a name
  containing ``eps``, ``band`` or ``settle``, as ``SETTLE_RTOL``) on the other;
* the "last sample outside" scan: ``argmax`` of a time-reversed mask
  (``x[..., ::-1]``);
* a 3 sigma: ``3 * std(...)`` (``np.std``/``np.nanstd``/``x.std()``, also
  inside ``float(...)``), in either order.

It is syntactic on purpose: it does not follow values through variables, so
it cannot flag unrelated code that merely uses ``abs`` or ``std``; the unit
tests of the checker below pin what it flags and what it leaves alone,
including the pre-issue-18 code it must catch.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "servoshape"
ALLOWED = {SRC / "metrics.py"}  # the one place of both rules

_ABS = {"abs", "fabs", "absolute"}
_STD = {"std", "nanstd"}
_WRAPPERS = {"float", "float64", "asarray"}  # value-preserving calls around a std


def _name(node: ast.AST) -> str:
    """``f`` of ``f(...)``, ``np.f(...)`` or ``x.f(...)``; '' otherwise."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return ""


def _is_abs_of_difference(node: ast.AST) -> bool:
    """``abs(a - b)`` / ``np.abs(a - b)``, possibly inside ``float(...)``."""
    while isinstance(node, ast.Call) and _name(node.func) in _WRAPPERS and node.args:
        node = node.args[0]
    return (
        isinstance(node, ast.Call)
        and _name(node.func) in _ABS
        and len(node.args) == 1
        and isinstance(node.args[0], ast.BinOp)
        and isinstance(node.args[0].op, ast.Sub)
    )


def _mentions_band(node: ast.AST) -> bool:
    """A name or attribute containing ``eps``, ``band`` or ``settle`` (a band, ``SETTLE_RTOL``)."""
    for sub in ast.walk(node):
        word = _name(sub).lower()
        if "eps" in word or "band" in word or "settle" in word:
            return True
    return False


def _is_std(node: ast.AST) -> bool:
    while isinstance(node, ast.Call) and _name(node.func) in _WRAPPERS and node.args:
        node = node.args[0]
    return isinstance(node, ast.Call) and _name(node.func) in _STD


def _is_three(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.Constant)
        and isinstance(node.value, int | float)
        and not isinstance(node.value, bool)
        and node.value == 3
    )


def _is_reversed(node: ast.AST) -> bool:
    """``x[::-1]`` or ``x[..., ::-1]`` (a slice with step -1 somewhere)."""
    if not isinstance(node, ast.Subscript):
        return False
    parts = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
    for p in parts:
        if isinstance(p, ast.Slice) and p.step is not None:
            step = p.step
            if isinstance(step, ast.UnaryOp) and isinstance(step.op, ast.USub):
                if isinstance(step.operand, ast.Constant) and step.operand.value == 1:
                    return True
    return False


def find_settle_logic(source: str, filename: str = "<snippet>") -> list[str]:
    """``file:line: what`` for every settle or 3 sigma re-implementation in ``source``."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source, filename)):
        where = f"{filename}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            for i, side in enumerate(sides):
                others = sides[:i] + sides[i + 1 :]
                if _is_abs_of_difference(side) and any(_mentions_band(o) for o in others):
                    found.append(f"{where}: band test abs(y - target) vs a band (use in_band)")
                    break
        elif isinstance(node, ast.Call) and _name(node.func) == "argmax" and node.args:
            if _is_reversed(node.args[0]):
                found.append(f"{where}: last-sample-outside scan (use settle_indices)")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
            if (_is_three(node.left) and _is_std(node.right)) or (
                _is_three(node.right) and _is_std(node.left)
            ):
                found.append(f"{where}: 3 * std (use metrics.sigma3)")
    return found


def test_no_settle_or_3sigma_logic_outside_metrics() -> None:
    files = sorted(p for p in SRC.rglob("*.py") if p not in ALLOWED)
    assert len(files) > 50  # the scan sees the package
    found = [
        hit
        for p in files
        for hit in find_settle_logic(p.read_text(encoding="utf-8"), str(p.relative_to(SRC)))
    ]
    assert not found, "settle / 3 sigma logic outside metrics.py:\n" + "\n".join(found)


def test_metrics_itself_holds_the_rules() -> None:
    """The checker sees the real implementations (it is not blind to them)."""
    hits = find_settle_logic((SRC / "metrics.py").read_text(encoding="utf-8"), "metrics.py")
    assert any("band test" in h for h in hits)
    assert any("last-sample-outside" in h for h in hits)
    assert any("3 * std" in h for h in hits)


# ------------------------------------------------------------------- the checker itself

_OLD_POPULATION = """
def settle_samples(Y, target, band):
    out = np.abs(Y - target) > band
    L = Y.shape[1]
    any_out = out.any(axis=1)
    last = L - 1 - np.argmax(out[:, ::-1], axis=1)
    res = np.where(any_out, last + 1, 0)
    res[out[:, -1]] = -1
    return res.astype(int)
"""


@pytest.mark.parametrize(
    ("snippet", "n_hits", "what"),
    [
        (_OLD_POPULATION, 2, "band test"),  # the pre-issue-18 population.settle_samples
        ("band = np.abs(y[k:] - tau) <= self.eps * (1 + rtol)", 1, "band test"),  # old sparse
        ("out = ~(abs(y - t) <= settle_band)", 1, "band test"),
        ("ok = eps >= float(np.abs(y - t))", 1, "band test"),  # band on the left
        ("m = np.abs(v - t) <= e * (1.0 + SETTLE_RTOL)", 1, "band test"),  # in_band's own
        ("last = K - np.argmax(out[:, ::-1], axis=1)", 1, "last-sample-outside"),  # old firmware
        ("s = 3.0 * float(np.std(yc))", 1, "3 * std"),  # the old atsumi_loop
        ("s = np.std(x, ddof=1) * 3", 1, "3 * std"),
        ("s = 3 * x.std(axis=0)", 1, "3 * std"),
    ],
)
def test_checker_flags_settle_and_3sigma_code(snippet: str, n_hits: int, what: str) -> None:
    hits = find_settle_logic(snippet)
    assert len(hits) == n_hits, hits
    assert what in hits[0]


@pytest.mark.parametrize(
    "snippet",
    [
        "ok = abs(ratio - r) > 1e-9 * r",  # a divisibility test
        "n = np.sum(np.abs(x - clo) <= tol * scl)",  # active rows of an LP
        "dev = np.abs(Y[:, k:] - target).max(axis=1)",  # a deviation, not a band test
        "bad = worst[i] > threshold * band",  # no abs(y - target)
        "x = x * (std / x.std())",  # scaling a signal to a standard deviation
        "y = 3 * np.mean(x)",
        "i = np.argmax(x)",
        "inside = in_band(y, target, eps)",  # the rule itself, called
        "k = settle_indices(Y, target, eps) <= k_star",
    ],
)
def test_checker_leaves_unrelated_code_alone(snippet: str) -> None:
    assert find_settle_logic(snippet) == []


# one name per result field: 3 sigma is ``three_sigma`` (JSON ``..._three_sigma_pct``);
# ``sigma3`` is only the function that computes it, and the deprecated aliases of renamed
# fields (``_moved.renamed``)
_OLD_3SIGMA = ("sigma3", "3sigma", "sigma_3")


def _three_sigma_names(tree: ast.AST) -> list[str]:
    """Field names, attribute targets, keyword names and string keys spelling 3 sigma otherwise."""
    skip = {
        id(sub)
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and _name(node.func) == "renamed"
        for sub in ast.walk(node)
    }  # the deprecated aliases name the old field on purpose
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        names: list[str] = []
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)  # a dataclass field
        elif isinstance(node, ast.keyword) and node.arg:
            names.append(node.arg)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if node.value.isidentifier():  # a JSON key, not prose
                names.append(node.value)
        elif isinstance(node, ast.Assign):
            if isinstance(node.value, ast.Call) and _name(node.value.func) == "renamed":
                continue  # the deprecated alias itself
            names += [t.id for t in node.targets if isinstance(t, ast.Name)]
        # module constants (BASELINE_3SIGMA_PCT) are not result fields
        found += [n for n in names if any(o in n for o in _OLD_3SIGMA) and not n.isupper()]
    return found


def test_one_name_for_three_sigma_fields() -> None:
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        # the function's own name and its exports are not result fields
        names = [n for n in _three_sigma_names(tree) if n != "sigma3"]
        bad += [f"{path.relative_to(SRC)}: {n}" for n in names]
    assert not bad, "spell 3 sigma fields three_sigma (one name per field):\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("snippet", "n_hits"),
    [
        ("x: float = 0.0\nnrpe_3sigma: float = 0.0", 1),
        ("d = {'sigma3_pct': 1.0}", 1),
        ("f(worst_sigma3=2)", 1),
        ("sigma3 = renamed('sigma3', 'three_sigma')", 0),
        ("d = {'three_sigma_pct': 1.0}\nthree_sigma: float = 1.0", 0),
        ("msg = 'the sigma3 of the PES'", 0),  # prose, not a key
    ],
)
def test_three_sigma_name_checker(snippet: str, n_hits: int) -> None:
    assert len(_three_sigma_names(ast.parse(snippet))) == n_hits
