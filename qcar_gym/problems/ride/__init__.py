"""The ride problem (its factory is registered as ``"ride"`` in :mod:`qcar_gym.problems.registry`)."""
