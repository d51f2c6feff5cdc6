"""Behaviour of every registered optimiser through ``optimizers.minimize`` (budget, box, seed, convergence)."""

from __future__ import annotations

import numpy as np
import pytest

import optimizers
from optimizers.budget import BudgetedObjective, BudgetExhausted, OutsideBoxError
from tests.support.rl_fast import rl_fast

NAMES = optimizers.available()


def fast(name, budget):
    """Small, fast settings per method for the generic property tests (the defaults are tested below): ``rl``
    trains whole one-step rollouts of a prime number of envs (tests/support/rl_fast.py), every other method its defaults."""
    return rl_fast(budget) if name == "rl" else {}


#: A box with mixed scales and signs, so mapping bugs show.
BOX = np.array([[0.0, 1.0], [-1e3, 2e3], [5.0, 6.0], [1e-3, 2e-3]])
CENTRE = np.array([1.5, -2.0, 3.0, -0.5])
SPHERE_BOX = np.array([[-5.0, 5.0]] * 4)


def sphere(X):
    return np.sum((X - CENTRE) ** 2, axis=1)


class Recorder:
    """Objective that records every design it is called with (independent of the optimiser's history)."""

    def __init__(self, bounds):
        self.bounds = np.asarray(bounds, float)
        self.calls = []

    def __call__(self, X):
        self.calls.append(np.array(X, copy=True))
        U = (X - self.bounds[:, 0]) / (self.bounds[:, 1] - self.bounds[:, 0])
        return np.sum((U - 0.3) ** 2, axis=1)

    @property
    def X(self):
        return np.concatenate(self.calls)


def test_available_lists_the_five_methods():
    assert set(NAMES) >= {"ga", "cmaes", "de", "random"}
    assert list(NAMES) == sorted(NAMES)


# rl: budget 1 (no training) and 203 (three updates of 61 and a final batch of 20); 37 adds nothing the other
# methods' 37 and rl's two budgets do not check
@pytest.mark.parametrize("name, budget", [(n, b) for b in (1, 37, 203) for n in NAMES if (n, b) != ("rl", 37)])
def test_budget_respected_exactly_and_inside_box(name, budget):
    f = Recorder(BOX)
    res = optimizers.minimize(name, f, BOX, budget=budget, seed=3, **fast(name, budget))
    seen = f.X
    assert seen.shape[0] == res.nfev == len(res.history) == budget
    assert np.all(seen >= BOX[:, 0]) and np.all(seen <= BOX[:, 1])
    np.testing.assert_array_equal(res.history.X, seen)  # history holds every evaluation, in order
    np.testing.assert_array_equal(res.history.f, f(seen))
    np.testing.assert_array_equal(res.history.best, np.minimum.accumulate(res.history.f))
    i = int(np.argmin(res.history.f))
    assert res.fun == res.history.f[i] and np.array_equal(res.x, res.history.X[i])
    assert res.name == name and res.seed == 3


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_history_and_generator_seed(name):
    # two separate runs, seeded with the int 7 and with a fresh Generator of seed 7, must agree; seed 8 must not
    runs = [optimizers.minimize(name, sphere, SPHERE_BOX, budget=120, seed=s, **fast(name, 120))
            for s in (7, np.random.default_rng(7), 8)]
    np.testing.assert_array_equal(runs[1].history.X, runs[0].history.X)
    np.testing.assert_array_equal(runs[1].history.f, runs[0].history.f)
    assert not np.array_equal(runs[2].history.X, runs[0].history.X)


@pytest.mark.parametrize("name", NAMES)
def test_no_global_random_state_used(name):
    import random

    import torch

    state = np.random.get_state()
    a = optimizers.minimize(name, sphere, SPHERE_BOX, budget=60, seed=1, **fast(name, 60))
    np.random.seed(12345)  # a different global state must not change the run
    before = (np.random.get_state()[1].copy(), random.getstate(), torch.get_rng_state().clone())
    b = optimizers.minimize(name, sphere, SPHERE_BOX, budget=60, seed=1, **fast(name, 60))
    np.testing.assert_array_equal(a.history.X, b.history.X)
    # ... and the run leaves the caller's global states as they were
    np.testing.assert_array_equal(np.random.get_state()[1], before[0])
    assert random.getstate() == before[1]
    assert torch.equal(torch.get_rng_state(), before[2])
    np.random.set_state(state)


def test_runs_in_threads_of_one_process_match_sequential_runs():
    """Two runs at once in one process (as in a threaded Dask worker) give their sequential histories."""
    from concurrent.futures import ThreadPoolExecutor

    def run(name, seed):
        return optimizers.minimize(name, sphere, SPHERE_BOX, budget=80, seed=seed, **fast(name, 80)).history.X

    jobs = [("rl", 1), ("rl", 2), ("cmaes", 3), ("ga", 4)]
    sequential = [run(*job) for job in jobs]
    with ThreadPoolExecutor(max_workers=2) as pool:
        threaded = list(pool.map(lambda job: run(*job), jobs))
    for job, s, t in zip(jobs, sequential, threaded):
        np.testing.assert_array_equal(s, t, err_msg=str(job))


def _median_best(name, budget, seeds, **opts):
    return float(np.median([optimizers.minimize(name, sphere, SPHERE_BOX, budget=budget, seed=s, **opts).fun
                            for s in seeds]))


@pytest.fixture(scope="module")
def random_floor():
    """Median best value of random search on the sphere at budget 1000 (about 1.3 for this box)."""
    return _median_best("random", 1000, range(5))


# cmaes at 300 evaluations (median best about 2e-4, a third of the generations of 1 000) against random search's
# floor at 1 000 (about 0.77): a stronger claim than at the same budget; de at 1 000 (median about 8e-3)
@pytest.mark.parametrize("name, budget", [("cmaes", 300), ("de", 1000)])
def test_sphere_clear_improvement_over_random(name, budget, random_floor):
    assert _median_best(name, budget, range(3)) < 0.05 * random_floor


@pytest.fixture(scope="module")
def rl_sphere_runs():
    """RL with its default options on the sphere at budget 1000, seeds 0 and 1 (run once, asserted on twice)."""
    return [optimizers.minimize("rl", sphere, SPHERE_BOX, budget=1000, seed=s) for s in range(2)]


def test_ga_beats_random_on_sphere(random_floor):
    assert _median_best("ga", 1000, range(3)) < 0.5 * random_floor


# The two RL-on-the-sphere checks (2 runs of 1000 evaluations, ~3 CPU-s) run with -m slow; the default suite checks
# both properties on the paper's objective at budget 300: test_rl_learns_on_the_paper_objective.
@pytest.mark.slow
def test_rl_beats_random_on_sphere(rl_sphere_runs, random_floor):
    assert float(np.median([r.fun for r in rl_sphere_runs])) < 0.5 * random_floor


@pytest.mark.slow
def test_rl_policy_improves_during_training(rl_sphere_runs):
    from optimizers.rl import RLOptions, plan_budget
    plan = plan_budget(1000, RLOptions())
    batch = plan.n_envs * plan.n_steps
    for res in rl_sphere_runs:
        f = res.history.f
        assert res.nfev == 1000
        assert np.median(f[plan.train - batch:plan.train]) < 0.2 * np.median(f[:batch])


def test_rl_sac_option_respects_budget_and_seed():
    # 8 envs, budget 21: two training steps (the second after learning_starts = 8: 4 gradient steps), 5 final
    runs = [optimizers.minimize("rl", sphere, SPHERE_BOX, budget=21, seed=2, algo="sac", n_envs=8)
            for _ in range(2)]
    assert runs[0].nfev == 21
    np.testing.assert_array_equal(runs[0].history.X, runs[1].history.X)


def test_callback_sees_progress_and_can_stop():
    seen = []

    def cb(p):
        seen.append((p.nfev, p.best_f, p.batch_f.size))
        return p.nfev >= 20

    res = optimizers.minimize("random", sphere, SPHERE_BOX, budget=100, seed=0, batch=10, callback=cb)
    assert res.nfev == 20 and res.message == "stopped by callback"
    assert [s[0] for s in seen] == [10, 20]
    assert seen[1][1] == res.fun == res.history.f.min()


# Errors ---------------------------------------------------------------------------------------------
def test_unknown_name_lists_available():
    with pytest.raises(ValueError, match=r"unknown optimizer 'nope'.*cmaes"):
        optimizers.minimize("nope", sphere, SPHERE_BOX, budget=10, seed=0)


@pytest.mark.parametrize("name", NAMES)
def test_unknown_option_lists_allowed(name):
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['bogus'\].*allowed"):
        optimizers.minimize(name, sphere, SPHERE_BOX, budget=10, seed=0, bogus=1)


@pytest.mark.parametrize("kwargs, match", [
    ({"budget": 0}, "budget=0"), ({"budget": 2.5}, "budget=2.5"), ({"budget": True}, "budget=True"),
    ({"seed": None}, "seed=None"), ({"seed": -1}, "seed=-1"), ({"seed": 1.0}, "seed=1.0"),
])
def test_bad_budget_or_seed(kwargs, match):
    args = {"budget": 10, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=match):
        optimizers.minimize("random", sphere, SPHERE_BOX, **args)


@pytest.mark.parametrize("bounds, match", [
    ([[0, 1, 2]], r"shape \(1, 3\)"), ([[1.0, 0.0]], r"bounds\[0\]"), ([[0, np.inf]], "non-finite"),
])
def test_bad_bounds(bounds, match):
    with pytest.raises(ValueError, match=match):
        optimizers.minimize("random", lambda X: X[:, 0], bounds, budget=10, seed=0)


@pytest.mark.parametrize("name, opts, match", [
    ("ga", {"preset": "x"}, "preset='x'"), ("ga", {"p_mutation": 1.5}, "p_mutation=1.5"),
    ("ga", {"bits": 60}, "bits=60"), ("ga", {"elitism": 30}, "elitism=30"),
    ("cmaes", {"sigma0": 0.0}, "sigma0=0.0"), ("cmaes", {"x0": "left"}, "x0='left'"),
    ("de", {"strategy": "best9"}, "strategy='best9'"), ("de", {"recombination": 2}, "recombination=2"),
    ("random", {"batch": 0}, "batch=0"),
])
def test_bad_option_values(name, opts, match):
    with pytest.raises(ValueError, match=match):
        optimizers.minimize(name, sphere, SPHERE_BOX, budget=10, seed=0, **opts)


def test_bad_objective_output_is_reported():
    with pytest.raises(ValueError, match="shape"):
        optimizers.minimize("random", lambda X: X, SPHERE_BOX, budget=10, seed=0)
    with pytest.raises(ValueError, match="finite"):
        optimizers.minimize("random", lambda X: np.full(len(X), np.nan), SPHERE_BOX, budget=10, seed=0)


# The shared wrapper -----------------------------------------------------------------------------------
def test_wrapper_cuts_the_last_batch_and_refuses_outside_box():
    f = Recorder(SPHERE_BOX)
    w = BudgetedObjective(f, SPHERE_BOX, budget=7)
    assert w(np.zeros((4, 4))).shape == (4,)
    with pytest.raises(BudgetExhausted):
        w(np.ones((5, 4)))
    assert w.nfev == 7 and f.X.shape == (7, 4) and np.all(f.X[4:] == 1.0)
    with pytest.raises(BudgetExhausted):
        w(np.ones((1, 4)))
    assert f.X.shape == (7, 4)
    w2 = BudgetedObjective(f, SPHERE_BOX, budget=7)
    with pytest.raises(OutsideBoxError, match=r"x\[2\]=5.5"):
        w2(np.array([[0.0, 0.0, 5.5, 0.0]]))
    assert w2.nfev == 0


# The paper's J_mixed --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    import qcar_gym
    prob = qcar_gym.make_problem("paper")
    return prob.objective("mixed"), prob.bounds, prob.reference("mixed").fun


# cmaes at 600 evaluations: 9e-8 (seeds 0-4: at most 9e-8); de popsize 3 at 2 000: 7e-9 (seeds 0-4: at most 1e-7)
@pytest.mark.parametrize("name, budget, opts", [("cmaes", 600, {}), ("de", 2000, {"popsize": 3})])
def test_reaches_paper_reference_optimum(paper, name, budget, opts):
    f, bounds, ref = paper
    res = optimizers.minimize(name, f, bounds, budget=budget, seed=0, **opts)
    assert res.nfev <= budget
    assert (res.fun - ref) / ref < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("name, budget", [("cmaes", 2000), ("de", 12000)])
def test_reaches_paper_reference_optimum_default_options_many_seeds(paper, name, budget):
    f, bounds, ref = paper
    for seed in range(5):
        res = optimizers.minimize(name, f, bounds, budget=budget, seed=seed)
        assert (res.fun - ref) / ref < 1e-6, (seed, res.fun)


# The RL method's budget split ------------------------------------------------------------------------
@pytest.mark.parametrize("budget", [1, 2, 3, 17, 100, 500, 2000, 2001])
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_plan_spends_the_budget_exactly(budget, algo):
    from optimizers.rl import RLOptions, plan_budget
    plan = plan_budget(budget, RLOptions(algo=algo))
    assert plan.train + plan.final == budget and plan.final >= 1
    per = plan.n_envs * plan.n_steps
    assert plan.train == plan.updates * per
    if plan.train:
        assert 2 <= plan.n_envs <= 16 and plan.final <= per  # the rest is less than one more batch (+1)


def _check_rl_learns_on_the_paper_objective(paper, **opts):
    from optimizers.rl import RLOptions, plan_budget

    f, bounds, _ = paper
    res = optimizers.minimize("rl", f, bounds, budget=300, seed=0, **opts)
    rnd = np.median([optimizers.minimize("random", f, bounds, budget=300, seed=s).fun for s in range(5)])
    assert res.fun < 0.5 * rnd
    # ... and the policy itself improves: its last training batch against its first (the sampled actions)
    plan = plan_budget(300, RLOptions(**opts))
    batch = plan.n_envs * plan.n_steps
    h = res.history.f
    assert res.nfev == 300 and plan.train >= 4 * batch
    assert np.median(h[plan.train - batch:plan.train]) < 0.2 * np.median(h[:batch])


def test_rl_learns_on_the_paper_objective(paper):
    # 23 envs, one step each (13 updates of 10 full-batch gradient steps, tests/support/rl_fast.py) learn about as well as
    # the defaults' 18 updates of 40 minibatch steps at a quarter of the cost: seeds 0-3 end at 0.16-0.17 of random
    # search's median (defaults: the same) with the last batch's median at 0.016-0.096 of the first's (seed 0:
    # 0.033; defaults 0.009-0.027)
    _check_rl_learns_on_the_paper_objective(paper, n_envs=23, n_steps=1)


# The default options (16 envs, n_steps from the budget: 18 updates of 40 gradient steps, ~3.3 CPU-s); the same
# method, budget and checks run in the default suite with other rollout sizes: test_rl_learns_on_the_paper_objective
@pytest.mark.slow
def test_rl_learns_on_the_paper_objective_with_default_options(paper):
    _check_rl_learns_on_the_paper_objective(paper)


# The env as an objective -------------------------------------------------------------------------------
ENV_ID = "qcar_gym/SeatSuspension-v0"


def test_env_objective_matches_the_problem():
    import qcar_gym
    from qcar_gym.envs.spaces import action_to_design
    f, bounds = optimizers.env_objective(ENV_ID)
    np.testing.assert_array_equal(bounds, [[-1.0, 1.0]] * 4)
    A = np.random.default_rng(0).uniform(-1, 1, size=(5, 4))
    prob = qcar_gym.make_problem("paper")
    expected = prob.objective("mixed")(action_to_design(A.astype(np.float32), prob.bounds, batched=True))
    np.testing.assert_allclose(f(A), expected, rtol=1e-12)
    import gymnasium as gym
    venv = gym.make_vec(ENV_ID, num_envs=3)
    fv, bv = optimizers.env_objective(venv)
    np.testing.assert_array_equal(bv, bounds)
    np.testing.assert_allclose(fv(A), expected, rtol=1e-12)  # 5 rows: a full chunk of 3 and a padded one


@pytest.mark.parametrize("name", NAMES)
def test_every_method_runs_on_the_env(name):
    # budget 20: the single env evaluates one design per step (~2 ms each); rl trains one rollout of 19 envs
    res = optimizers.minimize(name, *optimizers.env_objective(ENV_ID), budget=20, seed=0, **fast(name, 20))
    assert res.nfev == 20 and np.all(np.abs(res.history.X) <= 1.0)


def test_env_objective_rejects_multi_step_envs_and_stray_kwargs():
    import gymnasium as gym
    from gymnasium import spaces

    class Endless(gym.Env):
        action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 0.0, False, False, {}

    f, _ = optimizers.env_objective(Endless())
    with pytest.raises(ValueError, match="one step"):
        f(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="env_kwargs"):
        optimizers.env_objective(Endless(), objective="HA")


# Issue 10: errors, read-only batches, RL memory and temp files, light import ----------------------------------
@pytest.mark.parametrize("where", ["f", "g"])
@pytest.mark.parametrize("error", [TypeError("my objective's own type error"), ValueError("my own bad value"),
                                   KeyError("my key")])
def test_de_lets_the_objectives_own_error_out(where, error):
    def broken(X):
        raise error

    kwargs = {"constraints": broken} if where == "g" else {}
    f = sphere if where == "g" else broken
    with pytest.raises(type(error)) as info:
        optimizers.minimize("de", f, SPHERE_BOX, budget=100, seed=0, **kwargs)
    assert info.value is error  # the very exception, not scipy's "map-like callable" RuntimeError


@pytest.mark.parametrize("name", ["cmaes", "de", "ga", "random"])
def test_objective_writing_into_its_input_cannot_corrupt_the_run(name):
    writeable = []

    def vandal(X):
        writeable.append(X.flags.writeable)
        try:
            X[:] = 0.0
        except ValueError:  # numpy: "assignment destination is read-only"
            pass
        return sphere(X)

    def g_vandal(X):
        writeable.append(X.flags.writeable)
        with pytest.raises(ValueError, match="read-only"):
            X *= 2.0
        return (X[:, :1] - 1.0)

    clean = optimizers.minimize(name, sphere, SPHERE_BOX, budget=90, seed=4, constraints=lambda X: X[:, :1] - 1.0)
    dirty = optimizers.minimize(name, vandal, SPHERE_BOX, budget=90, seed=4, constraints=g_vandal)
    assert writeable and not any(writeable)
    np.testing.assert_array_equal(dirty.history.X, clean.history.X)
    np.testing.assert_array_equal(dirty.history.f, sphere(dirty.history.X))
    np.testing.assert_array_equal(dirty.x, clean.x)


@pytest.mark.parametrize("algo, budget", [("ppo", 10**12), ("sac", 10**9)])
def test_rl_refuses_a_budget_whose_buffer_would_not_fit(algo, budget):
    with pytest.raises(ValueError, match=rf"budget={budget} would allocate [\d.e+]+ GiB .* the limit is 2 GiB"):
        optimizers.minimize("rl", sphere, SPHERE_BOX, budget=budget, seed=0, algo=algo)


def test_rl_buffer_estimate_of_ordinary_budgets_is_small():
    from optimizers.rl import RLOptions, buffer_bytes, plan_budget

    for algo in ("ppo", "sac"):
        opts = RLOptions(algo=algo)
        plan = plan_budget(2000, opts)
        # PPO: 16 envs x 7 steps x (1 obs + 4 actions + 6 scalars) float32; SAC: 2000 x (2 + 4 + 3) float32
        expected = 4 * 16 * 7 * 11 if algo == "ppo" else 4 * 2000 * 9
        assert buffer_bytes(plan, opts, 2000, 4) == expected


def test_rl_run_leaves_no_sb3_folder_in_the_temp_dir(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert tempfile.gettempdir() == str(tmp_path)
    optimizers.minimize("rl", sphere, SPHERE_BOX, budget=40, seed=0, **rl_fast(40))  # one update: SB3's learn runs
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")]


def test_rl_without_torch_or_sb3_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ImportError, match=r'pip install "qcar-gym\[rl\]"'):
        optimizers.minimize("rl", sphere, SPHERE_BOX, budget=40, seed=0)


def test_import_optimizers_loads_neither_cma_nor_torch_nor_sb3():
    from tests.support.fresh_interpreter import fresh_interpreter_report  # a new process's first import (shared with test_envs)

    assert fresh_interpreter_report()["heavy"] == []


# cmaes restarts (IPOP / BIPOP) ----------------------------------------------------------------------------------
RASTRIGIN_BOX = np.array([[-5.12, 5.12]] * 2)


def rastrigin(X):
    return 10.0 * X.shape[1] + np.sum(X**2 - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


@pytest.mark.slow  # the restart rules themselves: test_cmaes_restart_populations_follow_pycmas_rules_and_the_budget
def test_cmaes_ipop_restarts_help_on_rastrigin_at_a_fixed_budget():
    seeds = range(6)
    single = [optimizers.minimize("cmaes", rastrigin, RASTRIGIN_BOX, budget=3000, seed=s) for s in seeds]
    ipop = [optimizers.minimize("cmaes", rastrigin, RASTRIGIN_BOX, budget=3000, seed=s, restarts=9)
            for s in seeds]
    assert all(r.nfev < 3000 for r in single)  # one run stops by pycma's criteria well before the budget
    assert all(r.nfev == 3000 for r in ipop)
    solved = lambda runs: sum(r.fun < 1e-6 for r in runs)  # noqa: E731  (global minimum 0 at the origin)
    assert solved(ipop) >= solved(single) + 2
    assert np.median([r.fun for r in ipop]) < np.median([r.fun for r in single])
    assert all(b.fun <= a.fun for a, b in zip(single, ipop))  # the first run is the same run


@pytest.mark.parametrize("strategy", ["ipop", "bipop"])
def test_cmaes_restart_populations_follow_pycmas_rules_and_the_budget(strategy, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # A flat objective: pycma stops every run after its first generation (flat fitness), so 300 evaluations hold
    # many runs and restart decisions (ipop: populations 6 .. 96, five runs, the sixth cut; bipop: 19 runs, the last
    # cut, five of them large: 6 .. 96) for a seventh (ipop) to a third (bipop) of the CPU of 2 500 evaluations on
    # Rastrigin (three or four runs). The populations depend on the rules and the seed only;
    # test_cmaes_ipop_restarts_help_on_rastrigin_at_a_fixed_budget (slow) runs the restarts on Rastrigin.
    def flat(X):
        return np.ones(len(X))

    sizes = []
    budget = 300
    kw = dict(budget=budget, seed=1, restarts=9, restart_strategy=strategy)
    res = optimizers.minimize("cmaes", flat, RASTRIGIN_BOX, callback=lambda p: sizes.append(p.batch_f.size), **kw)
    again = optimizers.minimize("cmaes", flat, RASTRIGIN_BOX, **kw)
    np.testing.assert_array_equal(res.history.X, again.history.X)
    assert res.nfev == budget and sum(sizes) == budget
    assert list(tmp_path.iterdir()) == []  # pycma wrote nothing
    runs = [s for i, s in enumerate(sizes[:-1]) if i == 0 or s != sizes[i - 1]]  # population of each run
    lam0 = 4 + int(3 * np.log(2))  # pycma's default for d = 2
    assert runs[0] == lam0 and len(runs) >= 3
    if strategy == "ipop":
        assert runs == [lam0 * 2**i for i in range(len(runs))]
    else:  # large runs double; small runs lie between lam0 and the last large population
        large = [lam0]
        for s in runs[1:]:
            if s == 2 * large[-1]:
                large.append(s)
            else:
                assert lam0 <= s <= large[-1]
        assert len(large) >= 2 and len(large) < len(runs)


def test_cmaes_restart_options_are_validated():
    with pytest.raises(ValueError, match=r"restarts=-1; allowed: an int >= 0"):
        optimizers.minimize("cmaes", sphere, SPHERE_BOX, budget=10, seed=0, restarts=-1)
    with pytest.raises(ValueError, match=r"restart_strategy='lpop'; allowed: \['ipop', 'bipop'\]"):
        optimizers.minimize("cmaes", sphere, SPHERE_BOX, budget=10, seed=0, restart_strategy="lpop")
