"""Seeds of runs: one per (track key, label, label, index), stable across machines and Python versions."""

from __future__ import annotations

import hashlib

import numpy as np


def stable_int(text: str) -> int:
    """A 32-bit integer from a label, the same on every machine and Python (unlike ``hash``)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def run_seed(master_seed: int, problem: str, optimizer: str, index: int) -> int:
    """Seed of one run: ``SeedSequence(master_seed, spawn_key=(h(problem), h(optimizer), index))``.

    The key holds the run's own labels, so adding or removing problems, optimisers or seeds does not change any
    other run's seed. Returns a non-negative integer below ``2**63`` (what the optimiser gets and the files save).
    """
    ss = np.random.SeedSequence(master_seed, spawn_key=(stable_int(problem), stable_int(optimizer), int(index)))
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def fingerprint(definition: dict) -> str:
    """16 hex digits hashing a JSON-serialisable run definition (keys sorted)."""
    import json

    return hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:16]


__all__ = ["fingerprint", "run_seed", "stable_int"]
