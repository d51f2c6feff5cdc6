"""The house, read from the source (``ast``): no import circle, no import from a lower layer to a higher one, no
module over the size limit, no private name imported across modules, and no code outside a problem's own folder
that compares a problem's name."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("qcar_gym", "optimizers", "experiments")
#: Layers, lowest first: a module may import its own layer and those below (``cli`` is the only module of qcar_gym
#: that may import ``experiments``, at run time only). The control layer builds on the ride problem (its defaults),
#: and the co-design problem on the control layer; the longest matching prefix names a module's layer.
LAYERS = (
    "qcar_gym.utils", "qcar_gym.model", "qcar_gym.metrics", "qcar_gym.references", "qcar_gym.problems",
    "qcar_gym.control", "qcar_gym.problems.codesign", "qcar_gym.envs", "qcar_gym.reports", "optimizers",
    "experiments.infra", "experiments.config", "experiments.tracks", "experiments.report",
    "experiments.cli_dataset", "experiments.cli", "qcar_gym.cli",
)
FACES = ("qcar_gym", "experiments", "optimizers")  # package faces that re-export lazily
MAX_LINES = 400


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            if "scripts" in p.relative_to(ROOT).parts:  # benchmark scripts: not installed, not a layer
                continue
            out[".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")] = p
    return out


MODULES = _modules()


def _imports(name: str, path: pathlib.Path) -> list[tuple[str, list[str], int]]:
    """``(target module, imported names, line)`` of every import in a module (function-local ones too)."""
    tree = ast.parse(path.read_text())
    base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out += [(a.name, [], n.lineno) for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            b = base[: len(base) - (n.level - 1)] if n.level else []
            target = ".".join(b + ([n.module] if n.module else []))
            out.append((target, [a.name for a in n.names], n.lineno))
    return out


def _resolve(target: str, names: list[str]) -> set[str]:
    """The project modules an import statement reaches (a ``from pkg import submodule`` reaches the submodule)."""
    subs = {f"{target}.{n}" for n in names} & MODULES.keys()
    return subs or ({target} if target in MODULES else set())


def _layer(module: str) -> int | None:
    best = None
    for i, prefix in enumerate(LAYERS):
        if module == prefix or module.startswith(prefix + "."):
            if best is None or len(prefix) > len(LAYERS[best]):
                best = i
    return best


def _graph() -> dict[str, set[str]]:
    return {m: {d for t, ns, _ in _imports(m, p) for d in _resolve(t, ns) if d != m and d not in FACES}
            for m, p in MODULES.items() if m not in FACES}


def test_no_import_circle():
    graph = _graph()
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert circles == []


def test_no_import_from_a_lower_layer_to_a_higher_one():
    wrong = []
    for m, deps in _graph().items():
        lm = _layer(m)
        for d in deps:
            ld = _layer(d)
            if lm is not None and ld is not None and ld > lm:
                wrong.append(f"{m} imports {d}")
    assert wrong == []


def test_no_module_over_the_size_limit():
    assert [f"{p.relative_to(ROOT)} ({n} lines)" for p in MODULES.values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES] == []


def test_no_private_name_imported_across_modules():
    wrong = []
    for m, p in MODULES.items():
        for target, names, line in _imports(m, p):
            if target.split(".")[0] in PACKAGES:
                wrong += [f"{p.relative_to(ROOT)}:{line} imports {n} from {target}" for n in names
                          if n.startswith("_") and not n.startswith("__")]
    assert wrong == []


def _problem_names() -> set[str]:
    import qcar_gym

    return set(qcar_gym.problem_names()) | {"codesign", "control"}


def test_no_code_outside_a_problems_folder_compares_its_name():
    """A comparison (``==``, ``!=``, ``in``) or ``case`` against a registered problem's name is allowed only in the
    folder of that problem (``qcar_gym/problems/<name>/``): every other layer asks the problem (the contract)."""
    names = _problem_names()
    wrong = []
    for m, p in MODULES.items():
        own = p.parent.name if p.parent.parent.name == "problems" else None
        for n in ast.walk(ast.parse(p.read_text())):
            literals = []
            if isinstance(n, ast.Compare):
                for c in (n.left, *n.comparators):
                    if isinstance(c, ast.Constant):
                        literals.append(c.value)
                    elif isinstance(c, (ast.Tuple, ast.List, ast.Set)):
                        literals += [e.value for e in c.elts if isinstance(e, ast.Constant)]
            elif isinstance(n, ast.match_case) and isinstance(n.pattern, ast.MatchValue):
                literals.append(getattr(n.pattern.value, "value", None))
            hit = {x for x in literals if isinstance(x, str)} & names - {own}
            if hit:
                wrong.append(f"{p.relative_to(ROOT)}:{n.lineno}: {sorted(hit)}")
    assert wrong == []


@pytest.mark.parametrize("path", sorted((ROOT / "README.md",)))
def test_the_readme_is_short(path):
    assert len(path.read_text().splitlines()) <= 200
