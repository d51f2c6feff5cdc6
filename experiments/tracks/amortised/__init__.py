"""The amortised-design track of ``qcar bench``: one policy for every condition vs optimising each from scratch.

For an :class:`~experiments.config.AmortisedSpec` the track

1. draws a fixed, seeded **test set** of ``test_size`` conditions from the spec's condition space (seed
   :func:`experiments.infra.seeds.run_seed` ``(master_seed, "amortised:<name>", "test-set", 0)``; conditions with no
   feasible design are skipped, deterministically), held out from training: the RL policy and the dataset
   baselines draw their training conditions from other seed streams, continuously, and never see the test set;
2. solves each test condition's reference optimum ``f*(c)`` (``problem.with_conditions(**c).reference``:
   global, deterministic, best FEASIBLE value);
3. scores a design ``x`` at condition ``c`` by the contextual env's penalised objective ``s(x, c) = f(x, c) +
   P v(x, c)`` (``v`` the total constraint violation; ``P`` the spec's ``penalty``, default the project's one
   exact-penalty rule pooled over the test conditions, :func:`qcar_gym.problems.penalty.penalty_over_conditions`: exact on
   its grid at every test condition), so that ``regret = s(x, c) - f*(c) >= 0`` up to the solver's accuracy;
4. runs each method for each seed index and records the test-set regrets against the TOTAL evaluations the method
   used to produce its designs (a curve):

   * ``rl``: PPO (stable-baselines3) trained on the contextual env (:class:`qcar_gym.envs.sb3.
     ContextDesignVecEnv`: observation = normalised condition, reward = ``-s / scale``), ``budget`` env steps in all, then
     the policy's deterministic design for each test condition (predictions; not charged); checkpoints during
     training give the curve;
   * any registered optimiser (``cmaes``, ``de``, ``random``, ...): run from scratch on each test condition with
     ``budget // test_size`` evaluations of ``s(., c)``; the curve takes every condition's best-so-far at equal
     per-condition budgets;
   * ``dataset`` / ``dataset-idw``: the reference designs of ``K`` solved training conditions (``K`` in
     ``dataset_sizes``, nested), each CHARGED the solver's evaluations (``nfev``); the design proposed for a test
     condition is the nearest solved one in normalised condition coordinates (``dataset``) or the inverse-distance
     weighted mean of the 3 nearest (``dataset-idw``, in normalised design coordinates).

Files (below ``<out>/amortised/<name>/``, each written atomically, the method's ``.json`` last): ``test_set.json``
(conditions, ``f*``, penalty, and the definition they depend on) and ``<method>/seed-<k>.json`` (the curve:
evaluations, per-test-condition regrets and feasibility at each point, the final designs). A finished method file
with the same definition is reused on rerun, and so is a test set with the same definition.

``qcar bench --jobs N`` runs the track's independent pieces (:class:`Piece`) on the main sweep's pool of ``N``
spawned worker processes: the test set's reference solves (each round of candidates at once), then every
per-condition optimiser run, every dataset baseline's training-condition solve and every ``rl`` run of the pending
methods. Each piece is deterministic with its own seed and the method files are assembled in a fixed order, so
the results are the same for any ``N``.
"""
