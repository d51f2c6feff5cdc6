"""The co-design problem (its factory is registered as ``"codesign"`` in :mod:`qcar_gym.problems.registry`)."""
