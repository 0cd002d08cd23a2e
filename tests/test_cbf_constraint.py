"""The CBF condition written once (CbfConstraint) and the CBF controllers over any nominal."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.control import (
    CbfConstraint,
    CbfQpFilter,
    CbfQpSettings,
    CbfRejectController,
    LqrController,
    Nominal,
    SphereBarrier,
)
from cbfinc.errors import InvalidInputError


def test_cbf_constraint_forms_the_condition_and_checks_the_barrier() -> None:
    con = CbfConstraint.of(-0.5, [1.0, -2.0], 0.25, 2.0, 2)
    assert con.h == -0.5 and con.b == 0.25 + 2.0 * -0.5
    np.testing.assert_array_equal(con.a, [1.0, -2.0])
    # a·u + b: 0.3 - 0.4 - 0.75
    assert con.residual(np.array([0.3, 0.2])) == pytest.approx(-0.85)
    with pytest.raises(InvalidInputError, match=r"barrier gradient: must have shape \(2,\)"):
        CbfConstraint.of(0.0, [1.0], 0.0, 1.0, 2)
    with pytest.raises(InvalidInputError, match="barrier: must return a finite h"):
        CbfConstraint.of(0.0, [1.0, np.nan], 0.0, 1.0, 2)
    with pytest.raises(InvalidInputError, match="barrier: must return a finite h"):
        CbfConstraint.of(float("inf"), [1.0, 0.0], 0.0, 1.0, 2)


class _Bang:
    """A custom nominal: full speed toward the goal on every joint (no LQR anywhere)."""

    def __init__(self, u_max: np.ndarray) -> None:
        self.u_max = u_max

    def command(self, q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        return np.sign(q_goal - q) * self.u_max


def test_filter_and_reject_take_any_nominal() -> None:
    nominal = _Bang(np.array([1.0, 0.5]))
    assert isinstance(nominal, Nominal) and isinstance(LqrController([1.0]), Nominal)
    barrier = SphereBarrier([0.0, 0.0], 0.5, 0.1)
    alpha = 0.5
    filt = CbfQpFilter(barrier, nominal, CbfQpSettings(alpha=alpha))
    reject = CbfRejectController(barrier, nominal, CbfQpSettings(alpha=alpha))
    rng = np.random.default_rng(2)
    seen = {"filtered": 0, "vetoed": 0, "passed": 0}
    for _ in range(200):
        q, goal = rng.uniform(-1.5, 1.5, 2), rng.uniform(-1.5, 1.5, 2)
        h, a = barrier.value_and_grad(q, None)
        step = filt.step(q, None, goal)
        np.testing.assert_array_equal(step.u_nominal, nominal.command(q, goal))
        assert a @ step.u + alpha * h <= step.slack + 1e-12
        seen["filtered"] += step.active
        veto = reject.step(q, None, goal)
        breaks = a @ nominal.command(q, goal) + alpha * h > 0.0
        assert veto.active == breaks
        np.testing.assert_array_equal(veto.u, 0.0 if breaks else nominal.command(q, goal))
        seen["vetoed" if breaks else "passed"] += 1
    assert all(seen.values())


def test_cbf_controllers_reject_bad_parts() -> None:
    barrier = SphereBarrier([0.0, 0.0], 0.5)
    for cls in (CbfQpFilter, CbfRejectController):
        with pytest.raises(InvalidInputError, match="nominal: must provide u_max and command"):
            cls(barrier, object())
        with pytest.raises(InvalidInputError, match="barrier: must provide value_and_grad"):
            cls(object(), _Bang(np.ones(2)))
        with pytest.raises(InvalidInputError, match=r"nominal.u_max: must have entries > 0"):
            cls(barrier, _Bang(np.array([1.0, 0.0])))
        with pytest.raises(InvalidInputError, match="settings: must be a CbfQpSettings"):
            cls(barrier, _Bang(np.ones(2)), {"alpha": 1.0})

    class Short(_Bang):
        def command(self, q, q_goal):  # type: ignore[no-untyped-def]
            return np.zeros(1)

    with pytest.raises(InvalidInputError, match="nominal command: must have last dimension 2"):
        CbfQpFilter(barrier, Short(np.ones(2))).step(np.ones(2), None, np.zeros(2))
