"""The test suite: one folder per package layer (``model``, ``metrics``, ``references``, ``problems``, ``envs``,
``reports``, ``utils``), one for the optimisers (``optimizers``) and one for the benchmark (``experiments``);
shared helpers in ``tests/support`` (imported as ``tests.support.<name>``). Every test folder is a package, so
test modules of the same name in two folders do not collide."""
