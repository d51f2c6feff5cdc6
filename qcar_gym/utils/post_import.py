"""Run a function right after a top-level package is first imported (now, if it already is).

``import qcar_gym`` registers the package's Gymnasium ids without importing Gymnasium (or numpy) itself: the
registration runs when Gymnasium is imported, by whoever imports it first, so ``import qcar_gym`` and ``qcar
--version`` stay as light as the interpreter. A one-shot finder on :data:`sys.meta_path` finds the package's real
spec with the other finders and wraps its loader so that the function runs after the package's own code.
"""

from __future__ import annotations

import sys
from typing import Callable


class _RunAfterLoader:
    """The package's own loader, then ``callback()``."""

    def __init__(self, loader, callback: Callable[[], object]):
        self._loader = loader
        self._callback = callback

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        module.__loader__ = self._loader  # the package keeps its own loader (resources, reloads)
        module.__spec__.loader = self._loader
        self._callback()

    def __getattr__(self, name):  # get_resource_reader, is_package, ...: the package's own
        return getattr(self._loader, name)


class _AfterImport:
    def __init__(self, name: str, callback: Callable[[], object]):
        self.name = name
        self.callback = callback

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)  # one shot: the real spec, from the other finders (importlib.util costs imports)
        spec = None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find is not None else None
            if spec is not None:
                break
        if spec is not None and spec.loader is not None:
            spec.loader = _RunAfterLoader(spec.loader, self.callback)
        return spec


def when_imported(name: str, callback: Callable[[], object]) -> None:
    """Call ``callback()`` once the top-level package ``name`` has been imported: at once when it already is,
    else right after its first import completes."""
    if name in sys.modules:
        callback()
        return
    if not any(isinstance(f, _AfterImport) and f.name == name and f.callback is callback for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport(name, callback))


__all__ = ["when_imported"]
