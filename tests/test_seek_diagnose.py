"""Infeasibility diagnosis names the group that needs the least widening."""

from __future__ import annotations

import pytest

from servoshape.errors import InfeasibleError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek


def _double_integrator() -> ClosedLoop:
    return ClosedLoop.from_plant(
        DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    )


def test_tight_input_limit_is_reported_before_the_band():
    # 10 units in 6 samples needs |u| ~ 1.1; with u_max = 0.5 both relaxing u and
    # relaxing the band help, but the input limit needs far less widening
    res = seek(
        _double_integrator(), 10.0, 0.05, u_max=0.5, k_star=6, horizon=40, control_horizon=20
    )
    assert res.feasible is False
    assert res.blocking == "u"
    assert "widen u_max by x" in res.suggestion
    assert "settle_band" in res.suggestion  # the other candidate is listed too
    factor = float(res.suggestion.split("widen u_max by x")[1].split()[0])
    ok = seek(
        _double_integrator(),
        10.0,
        0.05,
        u_max=0.5 * factor * 1.001,
        k_star=6,
        horizon=40,
        control_horizon=20,
    )
    assert ok.feasible


def test_raise_infeasible_carries_the_diagnosis():
    with pytest.raises(InfeasibleError, match="'u' constraints block it") as info:
        seek(
            _double_integrator(),
            10.0,
            0.05,
            u_max=0.5,
            k_star=6,
            horizon=40,
            control_horizon=20,
            raise_infeasible=True,
        )
    assert info.value.blocking == "u"
