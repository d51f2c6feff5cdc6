"""The paper problem (its factory is registered as ``"paper"`` in :mod:`qcar_gym.problems.registry`)."""
