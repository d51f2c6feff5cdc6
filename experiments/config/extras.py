"""Every optional package a config needs, found before any run: a missing one is refused at load, naming its extra
(one :class:`qcar_gym.utils.extras.MissingExtraError`, exit 64), instead of failing run after run."""

from __future__ import annotations

from qcar_gym.utils.extras import MissingExtraError, available, extra_of


def needed_modules(config) -> list[tuple[str, str]]:
    """``(module, what needs it)`` of every optional package a config's runs and report import."""
    from experiments.config.control import ControlConfig
    from experiments.config.control import needed_modules as control_needs
    from experiments.config.mo import MOConfig

    if isinstance(config, ControlConfig):
        return control_needs(config)
    needs: list[tuple[str, str]] = []
    if isinstance(config, MOConfig):
        from optimizers.mo import required_modules

        needs.append(("moocore", "the MO report (hypervolume, IGD+)"))
        for m in config.methods:
            needs += [(mod, f"MO method {m.name!r} ({m.method})") for mod in required_modules(m.method)]
        return needs
    from optimizers.registry import get_optimizer

    for o in config.optimizers:
        cls = get_optimizer(o.method)  # a peer whose library is missing raises MissingExtraError here
        needs += [(mod, f"optimiser {o.name!r} ({o.method})") for mod in cls.requires]
    for a in config.amortised:
        for m in a.methods:
            if m == "rl":
                needs += [(mod, f"the amortised track {a.name!r}'s rl method") for mod in ("torch", "stable_baselines3")]
            elif m not in ("dataset", "dataset-idw"):
                needs += [(mod, f"the amortised track {a.name!r}'s {m} method") for mod in get_optimizer(m).requires]
    if config.control is not None:
        needs += control_needs(config.control)
    return needs


def check_extras(config, *, scheduler: str | None = None) -> None:
    """Raise :class:`MissingExtraError` naming every missing extra of ``config`` (and of ``--scheduler``)."""
    needs = needed_modules(config)
    if scheduler is not None:
        needs.append(("distributed", "--scheduler (runs on a Dask cluster)"))
    missing = [(mod, what) for mod, what in needs if not available(mod)]
    if missing:
        extras = sorted({extra_of(mod) for mod, _ in missing})
        lines = "; ".join(f"{what} needs {mod!r}" for mod, what in dict.fromkeys(missing))
        raise MissingExtraError(f"this config needs optional packages that are not installed ({lines}): pip install "
                                f"\"qcar-gym[{','.join(extras)}]\" (or \"qcar-gym[all]\")")


__all__ = ["check_extras", "needed_modules"]
