"""Constraints are used or refused, never ignored: multistart's SLSQP local runs, the refusal of methods that
cannot use them (at ``minimize`` and when a bench config loads), and real-valued objectives only."""

from __future__ import annotations

import numpy as np
import pytest

import optimizers
from experiments.config import config_from_dict


def disc(X):
    """min x0 + x1 s.t. x0^2 + x1^2 >= 1 on [0, 2]^2: the optimum 1 at (1, 0) or (0, 1), the box corner
    (0, 0) infeasible."""
    return X[:, 0] + X[:, 1]


def outside_unit_circle(X):
    return (1.0 - X[:, 0] ** 2 - X[:, 1] ** 2)[:, None]


def test_multistart_keeps_the_constraints_and_finds_the_constrained_optimum():
    res = optimizers.minimize("multistart", disc, [[0.0, 2.0], [0.0, 2.0]], budget=300, seed=3,
                              constraints=outside_unit_circle)
    assert res.feasible and res.nfev == 300
    assert res.fun == pytest.approx(1.0, abs=1e-6)  # the analytic constrained optimum
    # the unconstrained run goes to the corner the constraint forbids
    free = optimizers.minimize("multistart", disc, [[0.0, 2.0], [0.0, 2.0]], budget=300, seed=3)
    assert free.fun == pytest.approx(0.0, abs=1e-9)


def test_multistart_on_the_ride_problem_is_feasible():
    import qcar_gym

    prob = qcar_gym.make_problem("ride")
    res = optimizers.minimize("multistart", prob.objective("AW_seat"), prob.bounds, budget=200, seed=1,
                              constraints=prob.constraint_function())
    assert res.feasible
    assert np.mean(res.history.violation == 0) > 0.1
    assert res.fun <= 1.01 * prob.reference("AW_seat").fun


@pytest.mark.parametrize("name, options", [("multistart", {"local": "L-BFGS-B"}),
                                           ("multistart", {"local": "Nelder-Mead"})])
def test_methods_that_cannot_use_constraints_are_refused(name, options):
    with pytest.raises(ValueError, match=r"cannot use constraints .*methods that use them"):
        optimizers.minimize(name, disc, [[0.0, 2.0], [0.0, 2.0]], budget=10, seed=0,
                            constraints=outside_unit_circle, **options)


def test_a_peer_is_refused_constraints():
    pytest.importorskip("nevergrad")
    with pytest.raises(ValueError, match=r"'nevergrad:OnePlusOne' cannot use constraints"):
        optimizers.minimize("nevergrad:OnePlusOne", disc, [[0.0, 2.0], [0.0, 2.0]], budget=10, seed=0,
                            constraints=outside_unit_circle)


def test_every_builtin_says_how_it_uses_constraints():
    table = optimizers.constraint_handling()
    assert set(table) == set(optimizers.available())
    assert all(isinstance(how, str) and how for how in table.values())
    assert optimizers.constrained_methods() == optimizers.available()


def test_a_config_pairing_a_constrained_problem_with_such_a_method_fails_at_load():
    base = {"experiment": {"budget": 10, "seeds": 1}, "problems": [{"problem": "ride", "objective": "AW_seat"}]}
    with pytest.raises(ValueError, match=r"optimizers\[0\] \(optimiser 'ms'.*cannot use constraints.*\['AW_seat'\]"):
        config_from_dict({**base, "optimizers": [{"name": "ms", "method": "multistart",
                                                  "options": {"local": "Nelder-Mead"}}]})
    config_from_dict({**base, "optimizers": [{"name": "multistart"}]})  # auto: SLSQP
    # the paper problem has no constraints: any local method
    config_from_dict({"experiment": {"budget": 10, "seeds": 1}, "problems": [{"objective": "HA"}],
                      "optimizers": [{"name": "ms", "method": "multistart", "options": {"local": "Nelder-Mead"}}]})


@pytest.mark.parametrize("what", ["objective", "constraints"])
def test_complex_values_are_refused_not_cast(what):
    f = (lambda X: X[:, 0] + 0.5j) if what == "objective" else disc
    g = (lambda X: (X[:, :1] - 1.0) * (1 + 1e-3j)) if what == "constraints" else None
    with pytest.raises(ValueError, match=rf"{what} returned complex values"):
        optimizers.minimize("random", f, [[0.0, 2.0], [0.0, 2.0]], budget=5, seed=0, constraints=g)
