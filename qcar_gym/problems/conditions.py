"""Operating conditions as first-class inputs: who drives, on which road, how fast.

A design problem is solved for one condition (driver mass, road class, speed); a population study or an amortised
design policy needs many. Each problem declares its conditions as its ``condition_space`` attribute (a
:class:`ConditionSpace`); the built-in ones:

========= ================================ ===========================================================
problem   condition                        range
========= ================================ ===========================================================
paper     ``m`` driver mass [kg]           [50, 110]
ride      ``m`` driver mass [kg]           [50, 110]
ride      ``speed`` driving speed [m/s]    [10, 35]
ride      ``road_class`` ISO 8608 class    ``A, B, C, D, E``
========= ================================ ===========================================================

>>> import numpy as np, qcar_gym
>>> space = qcar_gym.make_problem("ride").condition_space
>>> space.names
('m', 'speed', 'road_class')
>>> c = space.sample(np.random.default_rng(0), 3)
>>> space.normalise(c).shape
(3, 3)

Per-row conditions go through the batched evaluators (``prob.evaluate(X, conditions={"m": (n,), ...})``): a driver
mass per row enters the mass vector of the model (``(n, 4)``, :func:`qcar_gym.model.state_space.mass_vector`), and on the
ride problem road class and speed only scale the road-velocity density ``q`` (one per row). So a batch of mixed
conditions costs what a batch of one condition costs.

Much of the ride condition space has NO feasible design in the paper's box: at class D and E no grid design
meets the rattle-space constraint at any speed or mass, nor at class C near 35 m/s. Those conditions have no
reference optimum (:class:`~qcar_gym.problems.store.NoFeasibleDesign`), and a narrower space
(:meth:`ConditionSpace.restrict`) keeps a study on the feasible part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: A continuous condition's range is ``(lo, hi)``; a categorical one's is the tuple of its choices (str).
Range = tuple


@dataclass(frozen=True)
class ConditionSpace:
    """The conditions of one problem: names, units and ranges (continuous ``(lo, hi)`` or categorical choices).

    Attributes
    ----------
    problem : str
        The registered problem these conditions belong to.
    names : tuple of str
        Condition names, in the column order of :meth:`normalise`.
    bounds : tuple
        Per name: ``(lo, hi)`` floats (continuous) or a tuple of str choices (categorical).
    units : tuple of str
        Per name: the unit (``""`` for categorical).
    """

    problem: str
    names: tuple[str, ...]
    bounds: tuple[Range, ...]
    units: tuple[str, ...]

    def __post_init__(self) -> None:
        if not (len(self.names) == len(self.bounds) == len(self.units)) or not self.names:
            raise ValueError(f"names, bounds and units must have the same non-zero length, got {self.names!r}, "
                             f"{self.bounds!r}, {self.units!r}")
        for name, b in zip(self.names, self.bounds):
            if _is_categorical(b):
                if len(b) < 1 or len(set(b)) != len(b):
                    raise ValueError(f"categorical condition {name!r} needs distinct choices, got {b!r}")
            elif not (len(b) == 2 and all(isinstance(v, float) and math.isfinite(v) for v in b) and b[0] <= b[1]):
                raise ValueError(f"continuous condition {name!r} needs finite floats lo <= hi, got {b!r}")

    # Description ------------------------------------------------------------------------------
    @property
    def ranges(self) -> dict[str, Range]:
        """``{name: (lo, hi)}`` for continuous conditions, ``{name: (choice, ...)}`` for categorical ones."""
        return dict(zip(self.names, self.bounds))

    def is_categorical(self, name: str) -> bool:
        """Whether condition ``name`` takes one of a set of choices."""
        return _is_categorical(self.ranges[self._known(name)])

    @property
    def gym_space(self):
        """``Box(0, 1, (k,), float32)``: the normalised condition (:meth:`normalise`)."""
        from gymnasium import spaces

        k = len(self.names)
        return spaces.Box(low=np.zeros(k, np.float32), high=np.ones(k, np.float32), dtype=np.float32)

    # Checks -------------------------------------------------------------------------------------
    def check(self, conditions: dict[str, Any], n: int | None = None) -> dict[str, np.ndarray]:
        """Validate ``conditions`` (``{name: scalar or (n,) array}``, any subset of :attr:`names`) and return them as
        ``(n,)`` arrays (float for continuous, str for categorical; scalars broadcast to ``n``, default 1 or the
        length of the arrays given).

        Raises ``ValueError`` naming the condition, the value and the allowed range for an unknown name, a value
        outside the range, a non-finite or non-numeric value, an unknown choice, or arrays of unequal lengths.
        """
        if not isinstance(conditions, dict):
            raise ValueError(f"conditions must be a dict {{name: value(s)}} over {list(self.names)}, got {conditions!r}")
        for name in conditions:
            self._known(name)
        arrays = {name: np.asarray(v) for name, v in conditions.items()}
        lengths = {name: a.shape[0] for name, a in arrays.items() if a.ndim}
        for name, a in arrays.items():
            if a.ndim > 1:
                raise ValueError(f"condition {name!r} must be a scalar or a 1-D array, got shape {a.shape}")
        if n is None:
            n = max(lengths.values(), default=1)
        bad = {name: k for name, k in lengths.items() if k != n}
        if bad:
            raise ValueError(f"every condition array must have length {n} (one per design), got lengths {bad}")
        out = {}
        for name, a in arrays.items():
            b = self.ranges[name]
            a = np.broadcast_to(a, (n,))
            if _is_categorical(b):
                if a.dtype.kind not in "UO":
                    raise ValueError(f"condition {name!r} must be one of {list(b)}, got {a[0]!r}")
                unknown = [v for v in a if not (isinstance(v, str) and v in b)]
                if unknown:
                    v = unknown[0]
                    raise ValueError(f"condition {name!r} must be one of {list(b)}, got "
                                     f"{(str(v) if isinstance(v, str) else v)!r}")
                out[name] = np.array(a, dtype=str)
            else:
                if a.dtype.kind not in "iuf":  # no bools, strings or objects: nothing is coerced
                    raise ValueError(f"condition {name!r} must be a number in [{b[0]!r}, {b[1]!r}] {self._unit(name)}, "
                                     f"got {a.reshape(-1)[0]!r} (dtype {a.dtype})")
                f = a.astype(float)
                wrong = ~(np.isfinite(f) & (f >= b[0]) & (f <= b[1]))
                if wrong.any():
                    i = int(np.argmax(wrong))
                    raise ValueError(f"condition {name!r} = {float(f[i])!r} (row {i}) is outside its range "
                                     f"[{b[0]!r}, {b[1]!r}] {self._unit(name)} of problem {self.problem!r}")
                out[name] = f.copy()
        return out

    def _known(self, name: str) -> str:
        if name not in self.names:
            raise ValueError(f"unknown condition {name!r} for problem {self.problem!r}; conditions: {list(self.names)}")
        return name

    def _unit(self, name: str) -> str:
        return self.units[self.names.index(name)]

    # Sampling and coordinates ---------------------------------------------------------------------
    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """``n`` conditions drawn uniformly from ``rng``: continuous ones uniform on ``[lo, hi]``, categorical ones
        uniform over the choices (in :attr:`names` order, one draw per name)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator (np.random.default_rng(seed)), got {rng!r}")
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        out = {}
        for name, b in zip(self.names, self.bounds):
            if _is_categorical(b):
                out[name] = np.array(b, dtype=str)[rng.integers(0, len(b), size=int(n))]
            else:
                out[name] = rng.uniform(b[0], b[1], size=int(n))
        return out

    def normalise(self, conditions: dict[str, Any]) -> np.ndarray:
        """``(n, k)`` float32 in ``[0, 1]``: continuous ``(v - lo) / (hi - lo)`` (0 when ``lo == hi``), categorical
        the choice's index / (number of choices - 1) (0 for a single choice). Every condition must be given."""
        c = self.check(conditions)
        missing = [name for name in self.names if name not in c]
        if missing:
            raise ValueError(f"normalise needs every condition of {self.problem!r}: missing {missing}")
        n = next(iter(c.values())).shape[0]
        U = np.empty((n, len(self.names)))
        for j, (name, b) in enumerate(zip(self.names, self.bounds)):
            if _is_categorical(b):
                idx = np.array([b.index(v) for v in c[name]], dtype=float)
                U[:, j] = idx / (len(b) - 1) if len(b) > 1 else 0.0
            else:
                span = b[1] - b[0]
                U[:, j] = (c[name] - b[0]) / span if span > 0 else 0.0
        return U.astype(np.float32)

    def grid(self, levels: dict[str, int] | int = 5) -> dict[str, np.ndarray]:
        """Full-factorial grid: ``levels`` equally spaced values of each continuous condition (ends included; an
        int for all, or ``{name: count}``) times every choice of each categorical one. Rows vary the last name
        fastest. A count for a categorical condition, an unknown name or a count that is not a positive integer
        raises ``ValueError``."""
        if isinstance(levels, (int, np.integer)) and not isinstance(levels, (bool, np.bool_)):
            counts = {name: levels for name, b in zip(self.names, self.bounds) if not _is_categorical(b)}
        elif isinstance(levels, dict):
            counts = dict(levels)
        else:
            raise ValueError(f"levels must be a positive integer or {{name: count}}, got {levels!r}")
        for name in counts:
            self._known(name)
            if self.is_categorical(name):
                raise ValueError(f"levels[{name!r}]: condition {name!r} is categorical (choices "
                                 f"{list(self.ranges[name])}): a grid takes every choice; narrow them with "
                                 f"restrict({name}=(...))")
        axes = []
        for name, b in zip(self.names, self.bounds):
            if _is_categorical(b):
                axes.append(np.arange(len(b)))
                continue
            k = counts.get(name, 5)
            if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 1:
                raise ValueError(f"levels[{name!r}] must be a positive integer, got {k!r}")
            axes.append(np.linspace(b[0], b[1], int(k)) if k > 1 else np.array([0.5 * (b[0] + b[1])]))
        mesh = np.meshgrid(*axes, indexing="ij")
        out = {}
        for name, b, g in zip(self.names, self.bounds, mesh):
            out[name] = np.array(b, dtype=str)[g.ravel()] if _is_categorical(b) else g.ravel().astype(float)
        return out

    def restrict(self, **ranges) -> "ConditionSpace":
        """A narrower space: ``name=(lo, hi)`` inside the continuous range, or ``name=(choice, ...)`` a subset of
        the categorical choices (e.g. ``restrict(road_class=("A", "B", "C"), speed=(10.0, 25.0))``)."""
        bounds = list(self.bounds)
        for name, r in ranges.items():
            i = self.names.index(self._known(name))
            b = self.bounds[i]
            r = tuple(r) if isinstance(r, (tuple, list)) else r
            if _is_categorical(b):
                if not isinstance(r, tuple) or not r or not all(isinstance(v, str) and v in b for v in r):
                    raise ValueError(f"restrict {name!r}: choices must be a non-empty subset of {list(b)}, got {r!r}")
                bounds[i] = tuple(v for v in b if v in r)
            else:
                ok = isinstance(r, tuple) and len(r) == 2 and all(
                    isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, (bool, np.bool_))
                    for v in r)
                if not ok or not (b[0] <= float(r[0]) <= float(r[1]) <= b[1]):
                    raise ValueError(f"restrict {name!r}: range must be (lo, hi) with {b[0]!r} <= lo <= hi <= "
                                     f"{b[1]!r} {self._unit(name)}, got {r!r}")
                bounds[i] = (float(r[0]), float(r[1]))
        return ConditionSpace(self.problem, self.names, tuple(bounds), self.units)

    def row(self, conditions: dict[str, np.ndarray], i: int) -> dict[str, Any]:
        """Row ``i`` of a dict of condition arrays as plain Python values (float or str)."""
        return {name: (str(v[i]) if v.dtype.kind in "UO" else float(v[i])) for name, v in conditions.items()}

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {"problem": self.problem, "conditions": [
            {"name": n, "unit": u, **({"choices": list(b)} if _is_categorical(b) else {"range": list(b)})}
            for n, b, u in zip(self.names, self.bounds, self.units)]}


def _is_categorical(b) -> bool:
    return len(b) > 0 and all(isinstance(v, str) for v in b)


#: Driver mass range [kg] of every built-in problem (a 5th to 95th percentile adult population and beyond).
MASS_RANGE: tuple[float, float] = (50.0, 110.0)


__all__ = ["MASS_RANGE", "ConditionSpace"]
