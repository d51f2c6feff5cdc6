"""Check a problem against the contract of :class:`~qcar_gym.problems.base.Problem` (as Gymnasium's
``utils.env_checker.check_env`` checks an env): declared names and units, shapes, validation, batch
independence, determinism, constraints, picklable objectives, fingerprint and configuration round trip,
conditions, observation, and (optionally) the reference optimum against a random sample.

>>> import qcar_gym
>>> qcar_gym.check_problem(qcar_gym.make_problem("paper"), reference=False)
"""

from __future__ import annotations

import json
import math
import pickle

import numpy as np

from qcar_gym.problems.base import Problem
from qcar_gym.problems.store import NoFeasibleDesign


class ProblemCheckError(AssertionError):
    """A problem breaks the contract (the message says where)."""


def _require(ok: bool, what: str) -> None:
    if not ok:
        raise ProblemCheckError(what)


def _sample(prob: Problem, rng: np.random.Generator, n: int) -> np.ndarray:
    b = prob.bounds
    return b[:, 0] + rng.random((n, b.shape[0])) * (b[:, 1] - b[:, 0])


def check_declarations(prob: Problem) -> None:
    """Names, units, box and objectives are declared consistently."""
    _require(isinstance(prob, Problem), f"{prob!r} is not a qcar_gym Problem")
    _require(isinstance(prob.name, str) and bool(prob.name), f"name must be a non-empty string, got {prob.name!r}")
    d = len(prob.design_names)
    _require(d >= 1 and len(prob.design_units) == d, "design_names and design_units must have the same length >= 1")
    b = np.asarray(prob.bounds)
    _require(b.shape == (d, 2) and np.isfinite(b).all() and (b[:, 0] < b[:, 1]).all(),
             f"bounds must be a finite ({d}, 2) array with lo < hi, got {b!r}")
    for attr in ("metric_names", "objective_names"):
        names = getattr(prob, attr)
        _require(len(names) >= 1 and len(set(names)) == len(names), f"{attr} must be distinct and non-empty")
    _require(len(set(prob.constraint_names)) == len(prob.constraint_names), "constraint_names must be distinct")
    for name in prob.objective_names:
        _require(prob.canonical(name) == name, f"objective {name!r} is not canonical")
        _require(prob.metric_of(name) in prob.metric_names, f"objective {name!r} reads metric "
                                                            f"{prob.metric_of(name)!r}, which is not in metric_names")
    for alias in prob.aliases:
        _require(prob.canonical(alias) in prob.objective_names, f"alias {alias!r} names no objective")
    missing = [k for k in (*prob.metric_names, *prob.constraint_names) if k not in prob.units]
    _require(not missing, f"units lacks {missing}")
    _require(prob.canonical(None) == prob.objective_names[0], "the default objective must be objective_names[0]")
    _require(isinstance(prob.describe(), str), "describe() must return a string")


def check_evaluation(prob: Problem, rng: np.random.Generator, n: int = 6) -> None:
    """Shapes, finiteness, batch independence, determinism, validation and constraints of the evaluators."""
    X = _sample(prob, rng, n)
    m = prob.evaluate(X)
    _require(list(m) == list(prob.metric_names), f"evaluate keys {list(m)} != metric_names {list(prob.metric_names)}")
    for k, v in m.items():
        _require(v.shape == (n,) and v.dtype.kind == "f" and np.isfinite(v).all(), f"metric {k!r} must be finite "
                                                                                  f"floats of shape ({n},)")
    again = prob.evaluate(X.copy())
    _require(all(np.array_equal(m[k], again[k]) for k in m), "evaluate is not deterministic")
    for i in range(n):
        one = prob.evaluate(X[i])
        for k in m:
            _require(math.isclose(float(one[k][0]), float(m[k][i]), rel_tol=1e-12, abs_tol=1e-300),
                     f"metric {k!r} of design {i} depends on its batch ({one[k][0]!r} alone, {m[k][i]!r} in it)")
    for bad, what in ((X[:, :-1], "a wrong shape"), (np.full_like(X[:1], np.nan), "a NaN"),
                      (prob.bounds[:, 1][None] * 2.0 + 1.0, "a design outside the box")):
        try:
            prob.evaluate(bad)
        except ValueError:
            continue
        raise ProblemCheckError(f"evaluate accepted {what} instead of raising ValueError")
    g = prob.constraints(X)
    _require(list(g) == list(prob.constraint_names), f"constraints keys {list(g)} != {list(prob.constraint_names)}")
    v = prob.violation(X)
    want = (np.maximum(np.column_stack([g[k] for k in prob.constraint_names]), 0).sum(1) if g else np.zeros(n))
    _require(v.shape == (n,) and np.allclose(v, want, rtol=1e-12, atol=0), "violation != sum_j max(g_j, 0)")
    cf = prob.constraint_function()
    _require((cf is None) == (not prob.constraint_names), "constraint_function() must be None exactly when "
                                                          "there are no constraints")
    if cf is not None:
        _require(np.shape(cf(X)) == (n, len(prob.constraint_names)), "constraint_function(X) must be (n, k)")
    for name in prob.objective_names:
        f = prob.objective(name)
        values = f(X)
        _require(np.array_equal(values, m[prob.metric_of(name)]), f"objective({name!r}) differs from evaluate")
        _require(np.array_equal(pickle.loads(pickle.dumps(f))(X), values), f"objective({name!r}) does not pickle")


def check_identity(prob: Problem, rng: np.random.Generator) -> None:
    """Fingerprint, configuration round trip and conditions."""
    from qcar_gym.problems.registry import make_problem, problem_names

    fp = prob.fingerprint()
    _require(isinstance(fp, str) and len(fp) == 16 and all(c in "0123456789abcdef" for c in fp),
             f"fingerprint must be 16 hex digits, got {fp!r}")
    config = prob.to_config()
    _require(json.loads(json.dumps(config)) == config, "to_config() must be JSON data that round-trips")
    if prob.name in problem_names():
        again = make_problem(prob.name, **config)
        _require(again.fingerprint() == fp, f"make_problem({prob.name!r}, **to_config()) has another fingerprint")
    space = prob.condition_space
    if space is None:
        _require(prob.conditions == {}, "a problem without condition_space has no conditions")
        return
    _require(list(prob.conditions) == list(space.names), "conditions must name every condition of the space")
    _require(prob.with_conditions(**prob.conditions).fingerprint() == fp, "with_conditions(**conditions) must be "
                                                                          "the same problem")
    other = space.row(space.sample(rng, 1), 0)
    moved = prob.with_conditions(**other)
    X = _sample(prob, rng, 3)
    try:
        per_row = prob.evaluate(X, conditions={k: np.full(3, v) for k, v in other.items()})
    except ValueError as exc:
        if "per-row" not in str(exc):
            raise
        return  # a problem that takes no per-row conditions says so
    direct = moved.evaluate(X)
    for k in prob.metric_names:
        _require(np.allclose(per_row[k], direct[k], rtol=1e-9, atol=0),
                 f"metric {k!r} with per-row conditions {other} differs from with_conditions(...)")


def check_layers(prob: Problem) -> None:
    """What the layers above read: observation, named designs, default penalty."""
    obs = prob.observation()
    names, high = prob.observation_names, prob.observation_high()
    _require(obs.dtype == np.float32 and obs.ndim == 1 and obs.size == len(names) >= 1,
             "observation() must be a float32 (k,) array, k = len(observation_names) >= 1")
    _require(high.shape == obs.shape and (obs >= 0).all() and (obs <= high).all(), "observation outside [0, high]")
    for label, x in prob.named_designs().items():
        prob.validate(x)


def check_reference(prob: Problem, rng: np.random.Generator, n: int = 256) -> None:
    """The default objective's reference is a design of the box whose value is ``evaluate``'s, feasible when
    constrained, and no better design is among ``n`` random ones; the default penalty is finite and >= 0."""
    key = prob.default_objective
    try:
        ref = prob.reference(key)
    except NoFeasibleDesign:
        return
    x = prob.validate(ref.x)
    value = float(prob.evaluate(x)[prob.metric_of(key)][0])
    _require(math.isclose(value, ref.fun, rel_tol=1e-9), f"reference value {ref.fun!r} != evaluate {value!r}")
    _require(float(prob.violation(x)[0]) == 0.0, "the reference design violates a constraint")
    X = _sample(prob, rng, n)
    f = prob.objective(key)(X)
    ok = prob.violation(X) == 0
    _require(not ok.any() or f[ok].min() >= ref.fun * (1 - 1e-9) - 1e-12,
             f"a random design beats the reference of {key!r}: {f[ok].min()!r} < {ref.fun!r}")
    p = prob.default_penalty(key)
    _require(math.isfinite(p) and p >= 0 and (bool(prob.constraint_names) or p == 0),
             f"default_penalty must be finite and >= 0 (0 without constraints), got {p!r}")


def check_problem(prob: Problem, *, seed: int = 0, reference: bool = True) -> None:
    """Run every check of this module on ``prob`` (``reference=False`` skips the reference solve); raises
    :class:`ProblemCheckError` saying what is wrong, returns ``None`` when the problem keeps the contract."""
    rng = np.random.default_rng(seed)
    check_declarations(prob)
    check_evaluation(prob, rng)
    check_identity(prob, rng)
    check_layers(prob)
    if reference:
        check_reference(prob, rng)


__all__ = ["ProblemCheckError", "check_declarations", "check_evaluation", "check_identity", "check_layers",
           "check_problem", "check_reference"]
