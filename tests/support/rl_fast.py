"""Cheap options of the ``rl`` optimiser for the property tests (budget, seed, history, constraints, threads).

SB3's PPO runs ``n_epochs = 10`` passes over each rollout in minibatches of ``batch_size``; the ``rl`` method
takes a quarter of the rollout as ``batch_size`` when that divides it (then a third, a half, the whole: the
first of these that is >= 2). A one-step rollout of a PRIME number of envs (``n_steps=1``) therefore trains on the
whole rollout at once: 10 gradient steps per update instead of 40, about 0.05 CPU-s per update instead of 0.17.
The run is otherwise the ordinary method (training batches, then the final policy's mean and samples), so the
properties those tests check are the same; the tests that show learning pick their own options.
"""

from __future__ import annotations

#: Primes used as ``n_envs``: every budget of the property tests above 31 trains at least one whole update.
_PRIMES = (61, 31)


def rl_fast(budget: int) -> dict:
    """``rl`` options for a property test at ``budget``: one-step rollouts of 61 envs, or of 31 below 62."""
    n_envs = next((p for p in _PRIMES if budget > p), _PRIMES[-1])
    return {"n_envs": n_envs, "n_steps": 1}
