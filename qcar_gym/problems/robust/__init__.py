"""The robust problem (its factory is registered as ``"robust"`` in :mod:`qcar_gym.problems.registry`)."""
