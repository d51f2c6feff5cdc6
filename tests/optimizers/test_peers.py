"""Peer optimisers (nevergrad, optuna, pymoo), user code, entry points, multistart and the GA presets."""

from __future__ import annotations

import importlib.metadata
import sys
import textwrap
import threading

import numpy as np
import pytest

import optimizers
from optimizers import peers
from optimizers.budget import BudgetExhausted

BOUNDS = np.array([[-2.0, 3.0], [0.0, 10.0], [5.0, 6.0]])
CENTER = np.array([0.5, 7.0, 5.2])
SCALE = BOUNDS[:, 1] - BOUNDS[:, 0]


def quadratic(X):
    """Cheap quadratic with its minimum 0 at CENTER (inside the box)."""
    return (((X - CENTER) / SCALE) ** 2).sum(axis=1)


PEERS = [
    pytest.param("nevergrad:NGOpt", {}, id="ng-NGOpt"),  # picks COBYLA here (deterministic, starts at the centre)
    pytest.param("nevergrad:TwoPointsDE", {"num_workers": 8}, id="ng-TwoPointsDE-batch"),
    pytest.param("nevergrad:RealSpacePSO", {}, id="ng-RealSpacePSO"),
    pytest.param("optuna:TPE", {}, id="optuna-TPE"),
    pytest.param("optuna:CmaEs", {"batch": 6}, id="optuna-CmaEs-batch"),
    pytest.param("optuna:Random", {}, id="optuna-Random"),
    pytest.param("pymoo:GA", {"pop_size": 20}, id="pymoo-GA"),
    pytest.param("pymoo:DE", {"pop_size": 20}, id="pymoo-DE"),
    pytest.param("pymoo:PSO", {}, id="pymoo-PSO"),
    pytest.param("multistart", {}, id="multistart-lbfgsb"),
    pytest.param("multistart", {"local": "Nelder-Mead"}, id="multistart-nm"),
]
BUDGET = 40  # every method beats its first batch by then (measured at seed 7: optuna:Random aside, as below)


@pytest.mark.parametrize(("name", "options"), PEERS)
def test_peer_budget_box_seed_history(name, options):
    """Exact budget, inside the box, same seed -> same history, full history, better than its first batch."""
    global_state = np.random.get_state()
    res = optimizers.minimize(name, quadratic, BOUNDS, budget=BUDGET, seed=7, **options)
    again = optimizers.minimize(name, quadratic, BOUNDS, budget=BUDGET, seed=np.random.default_rng(7), **options)
    h = res.history
    assert res.nfev == BUDGET and len(h) == BUDGET and h.X.shape == (BUDGET, 3)
    assert np.all((h.X >= BOUNDS[:, 0]) & (h.X <= BOUNDS[:, 1]))
    np.testing.assert_array_equal(h.f, quadratic(h.X))  # the history is what was evaluated
    np.testing.assert_array_equal(h.best, np.minimum.accumulate(h.f))
    assert res.fun == h.f.min() and np.array_equal(res.x, h.X[np.argmin(h.f)])
    np.testing.assert_array_equal(h.X, again.history.X)  # int seed and Generator of that seed agree
    if name != "nevergrad:NGOpt":  # the seed reaches the method (NGOpt's pick here, COBYLA, uses no randomness)
        other = optimizers.minimize(name, quadratic, BOUNDS, budget=BUDGET, seed=8, **options)
        assert not np.array_equal(h.X, other.history.X)
    if name != "optuna:Random":  # random sampling need not beat its first batch
        first = max(options.get("num_workers", options.get("batch", options.get("pop_size", 1))), 10)
        assert res.fun < h.f[:first].min()
    # numpy's global random state is not consumed (nevergrad's own uses are seeded and restored)
    after = np.random.get_state()
    assert after[2] == global_state[2] and np.array_equal(after[1], global_state[1])


@pytest.mark.slow
def test_optuna_gp_budget_and_seed():
    res = optimizers.minimize("optuna:GP", quadratic, BOUNDS, budget=25, seed=1)
    again = optimizers.minimize("optuna:GP", quadratic, BOUNDS, budget=25, seed=1)
    assert res.nfev == 25
    np.testing.assert_array_equal(res.history.X, again.history.X)
    assert res.fun < res.history.f[:10].min()


def test_nevergrad_recast_threads_end_when_budget_or_error_stops_the_run():
    """Recast (thread-based) nevergrad optimisers leave no thread behind, also after an objective error."""
    before = threading.active_count()
    res = optimizers.minimize("nevergrad:Powell", quadratic, BOUNDS, budget=15, seed=0)
    assert res.nfev == 15
    calls = []

    def failing(X):
        calls.append(len(X))
        if len(calls) == 5:
            raise RuntimeError("boom")
        return quadratic(X)

    with pytest.raises(RuntimeError, match="boom"):
        optimizers.minimize("nevergrad:Cobyla", failing, BOUNDS, budget=50, seed=0)
    assert threading.active_count() == before


def test_nevergrad_metamodel_runs_under_numpy_2_4(monkeypatch):
    """nevergrad's metamodel calls float() on a 1-element array (numpy >= 2.4 refuses it): guarded, it runs.

    ``nevergrad:MetaModel`` fits its quadratic surrogate (and calls that float()) from about 30 evaluations on
    a 1-D box; NGOpt on these small boxes picks Cobyla and never reaches the metamodel (checked: no call at
    budgets 60-200 on 4-D), so the guard is exercised through MetaModel itself, and seen to be called.
    """
    optimizers.get_optimizer("nevergrad:MetaModel")  # imports nevergrad and installs the guard
    from nevergrad.optimization import metamodel

    guard = metamodel.float
    assert guard(np.array([0.25])) == 0.25 and guard(np.float64(2.0)) == 2.0  # what numpy < 2.4's float() did
    if tuple(int(p) for p in np.__version__.split(".")[:2]) >= (2, 4):
        with pytest.raises(TypeError):
            float(np.array([0.25]))  # the builtin the guard replaces in that module only
    calls = []
    monkeypatch.setattr(metamodel, "float", lambda v: calls.append(np.shape(v)) or guard(v))
    res = optimizers.minimize("nevergrad:MetaModel", lambda X: ((X - 0.3) ** 2).sum(axis=1), np.array([[0.0, 1.0]]),
                              budget=32, seed=1)
    assert calls and (1,) in calls  # the metamodel ran, on 1-element arrays
    assert res.nfev == 32 and res.fun < 1e-9  # a quadratic: the quadratic surrogate's proposal is its minimum


def test_peer_names_and_errors():
    with pytest.raises(ValueError, match="nevergrad has no optimizer 'NoSuchThing'"):
        optimizers.get_optimizer("nevergrad:NoSuchThing")
    with pytest.raises(ValueError, match="optuna sampler 'Foo' is not supported; allowed"):
        optimizers.get_optimizer("optuna:Foo")
    with pytest.raises(ValueError, match="pymoo algorithm 'NSGA2' is not supported"):
        optimizers.get_optimizer("pymoo:NSGA2")
    with pytest.raises(ValueError, match="unknown optimizer 'nope'"):
        optimizers.get_optimizer("nope")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['popsize'\]"):
        optimizers.minimize("nevergrad:NGOpt", quadratic, BOUNDS, budget=5, seed=0, popsize=3)
    with pytest.raises(ValueError, match="num_workers=0"):
        optimizers.minimize("nevergrad:NGOpt", quadratic, BOUNDS, budget=5, seed=0, num_workers=0)
    assert optimizers.get_optimizer("nevergrad:NGOpt") is optimizers.get_optimizer("nevergrad:NGOpt")
    assert optimizers.get_optimizer("optuna:TPE").name == "optuna:TPE"
    assert "multistart" in optimizers.available()


def test_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna -> ImportError
    monkeypatch.setattr(peers, "_CACHE", {})
    with pytest.raises(peers.MissingExtraError, match=r'pip install "qcar-gym\[peers\]"'):
        optimizers.get_optimizer("optuna:TPE")


# User code and entry points ----------------------------------------------------------------------------------------
USER_MODULE = '''
import numpy as np
import optimizers


class HalvingSearch(optimizers.Optimizer):
    """Samples around the best point with a radius that halves every batch."""

    def __init__(self, bounds, budget, rng, options):
        super().__init__(bounds, budget, rng, options)
        self.center = bounds.mean(axis=1)
        self.radius = 0.5 * (bounds[:, 1] - bounds[:, 0])

    def ask(self):
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        return np.clip(self.center + self.radius * self.rng.uniform(-1, 1, (8, self.dim)), lo, hi)

    def tell(self, X, f):
        self.center = X[np.argmin(f)]
        self.radius = self.radius * 0.7


def random_batches(objective, bounds, budget, rng, *, batch=5):
    """A plain function: uniform batches until the wrapper stops it."""
    while True:
        objective(bounds[:, 0] + rng.random((batch, len(bounds))) * (bounds[:, 1] - bounds[:, 0]))


NOT_A_METHOD = 42
'''


@pytest.fixture()
def user_module(tmp_path, monkeypatch):
    (tmp_path / "qcar_user_methods.py").write_text(textwrap.dedent(USER_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(peers, "_CACHE", {})
    yield "qcar_user_methods"
    sys.modules.pop("qcar_user_methods", None)


def test_user_code_optimizer_subclass_and_function(user_module):
    res = optimizers.minimize(f"{user_module}:HalvingSearch", quadratic, BOUNDS, budget=43, seed=3)
    assert res.nfev == 43 and res.name == f"{user_module}:HalvingSearch"
    assert res.fun < res.history.f[:8].min()
    res2 = optimizers.minimize(f"{user_module}:random_batches", quadratic, BOUNDS, budget=23, seed=3, batch=4)
    assert res2.nfev == 23
    rng = np.random.default_rng(3)  # the function's draws are the run's Generator's
    lo, span = BOUNDS[:, 0], BOUNDS[:, 1] - BOUNDS[:, 0]
    np.testing.assert_allclose(res2.history.X[:4], lo + rng.random((4, 3)) * span)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['size'\]"):
        optimizers.minimize(f"{user_module}:random_batches", quadratic, BOUNDS, budget=5, seed=0, size=2)
    with pytest.raises(ValueError, match="has no attribute 'nothing'"):
        optimizers.get_optimizer(f"{user_module}:nothing")
    with pytest.raises(ValueError, match="allowed: an optimizers.Optimizer subclass or a function"):
        optimizers.get_optimizer(f"{user_module}:NOT_A_METHOD")
    with pytest.raises(ValueError, match="cannot import module"):
        optimizers.get_optimizer("no_such_package_xyz.mod:thing")


def test_entry_point_group_registers_a_third_party_method(user_module, monkeypatch):
    ep = importlib.metadata.EntryPoint(name="halving", value=f"{user_module}:HalvingSearch",
                                       group=peers.ENTRY_POINT_GROUP)
    real = importlib.metadata.entry_points

    def fake_entry_points(**kw):
        if kw.get("group") == peers.ENTRY_POINT_GROUP:
            return importlib.metadata.EntryPoints([ep])
        return real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    assert peers.entry_point_names() == ("halving",)
    res = optimizers.minimize("halving", quadratic, BOUNDS, budget=30, seed=0)
    assert res.nfev == 30 and res.name == "halving"
    with pytest.raises(ValueError, match=r"installed: \['halving'\]"):
        optimizers.get_optimizer("halvin")


def test_entry_point_from_an_installed_distribution(user_module, tmp_path, monkeypatch):
    """A fake distribution on sys.path (a .dist-info with entry_points.txt) is found by importlib.metadata."""
    info = tmp_path / "qcar_fake_methods-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: qcar-fake-methods\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{peers.ENTRY_POINT_GROUP}]\nfake-random = {user_module}:random_batches\n")
    res = optimizers.minimize("fake-random", quadratic, BOUNDS, budget=12, seed=0)
    assert res.nfev == 12


# Multistart and the GA presets ---------------------------------------------------------------------------------
def test_multistart_restarts_and_finds_the_cf_optimum():
    """CF has a second basin ~15 % above the optimum: restarts from uniform points reach the reference."""
    import qcar_gym

    prob = qcar_gym.make_problem("paper")
    res = optimizers.minimize("multistart", prob.objective("CF"), prob.bounds, budget=500, seed=0)  # 2 starts
    ref = prob.reference("CF").fun
    assert res.nfev == 500
    assert (res.fun - ref) / ref < 1e-6


def test_multistart_is_exact_on_a_quadratic_and_restarts():
    opt_cls = optimizers.get_optimizer("multistart")
    from optimizers.budget import BudgetedObjective

    obj = BudgetedObjective(quadratic, BOUNDS, 400)
    m = opt_cls(BOUNDS, 400, np.random.default_rng(0), opt_cls.Options())
    with pytest.raises(BudgetExhausted):
        m.run(obj)
    assert obj.nfev == 400 and m.starts >= 2 and obj.best_f < 1e-12


def test_ga_presets_one_over_l_and_matlab():
    from optimizers.ga import GAOptions, GeneticAlgorithm

    box = np.array([[0.0, 1.0]] * 4)
    g = GeneticAlgorithm(box, 100, np.random.default_rng(0), GAOptions(preset="goldberg"))
    assert g.p_mutation == pytest.approx(1 / 120)  # 4 parameters x 30 bits
    m = GAOptions(preset="matlab")
    assert (m.population, m.elitism, m.p_crossover) == (50, int(np.ceil(0.05 * 50)), 0.8)
    with pytest.raises(ValueError, match=r"p_mutation='1/M'.*'1/L'"):
        GAOptions(p_mutation="1/M")
    res = optimizers.minimize("ga", quadratic, BOUNDS, budget=500, seed=0, preset="matlab")
    best_per_gen = [res.history.f[:50].min()] + [res.history.f[:50 + 47 * k].min() for k in range(1, 10)]
    assert res.nfev == 500 and np.all(np.diff(best_per_gen) <= 0)
    # elitism: generation k's best (re-found among its 47 new children or kept) never gets worse than before
    assert res.fun < res.history.f[:50].min()


def test_configs_accept_peer_methods_and_label_them_for_files(monkeypatch):
    from experiments.config import config_from_dict, load_config, with_overrides

    base = {"problems": [{"objective": "SD"}], "optimizers": [{"name": "tpe", "method": "optuna:TPE"}]}
    assert config_from_dict(base).optimizers[0].method == "optuna:TPE"
    bad = {"problems": [{"objective": "SD"}], "optimizers": [{"name": "x", "method": "nevergrad:Nope"}]}
    with pytest.raises(ValueError, match=r"optimizers\[0\] \(optimiser 'x', method 'nevergrad:Nope'\): nevergrad has "
                                         r"no optimizer"):
        config_from_dict(bad)
    added = with_overrides(config_from_dict(base), optimizers=["tpe", "nevergrad:TwoPointsDE"]).optimizers
    assert [(o.name, o.method) for o in added] == [("tpe", "optuna:TPE"),
                                                  ("nevergrad-TwoPointsDE", "nevergrad:TwoPointsDE")]
    peers_cfg, _ = load_config("experiments/configs/peers.toml")
    methods = {o.method for o in peers_cfg.optimizers}
    assert {"nevergrad:NGOpt", "optuna:TPE", "optuna:CmaEs", "pymoo:DE", "pymoo:GA", "ga", "cmaes", "de",
            "multistart", "random", "rl"} <= methods
    assert [p.objective for p in peers_cfg.problems] == ["mixed", "HA", "CF", "SD", "TD"]
