"""The registry of attacks: each name's class, the options it takes and how its budget is read; ``make_attack``.

Every attack of a threat model, a sweep cell, the CLI or a training run is built here, by name:

- **windowed** attacks (``las``, ``plan``, ``universal``, ``learned``) read ``budget`` as the window budget B over
  ``horizon`` H steps (default ``DEFAULT_HORIZON``) with the norms ``spatial`` / ``temporal``;
- **per-step** attacks (``random``, ``mas``) cap each step: ``budget`` is their per-step b, unless ``horizon`` is
  given, in which case b = ``step_budget(B, H, step_temporal)`` (``robust_rl.attacks.budget``): B / H with the
  default ``step_temporal=1`` (the paper's equal-budget comparison with LAS(B, H)), B / H^{1/p_t} when a threat
  model with ``step_budget: window`` passes its temporal norm.

Options an attack has no use for are dropped silently where the registry says so (``AttackSpec.ignores``: the
gradient options for the random baseline, the random baseline's ``paper_code`` for the rest), so one option set
serves a whole grid; any other unknown option is the constructor's error. A caller that needs something of
its own (a fitted pattern, a trained adversary, a fitted value) passes it as an option.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field

from robust_rl.attacks.base import Attack, check_budget
from robust_rl.attacks.budget import step_budget
from robust_rl.errors import UserError

DEFAULT_HORIZON = 5
GRADIENT_OPTIONS = frozenset({"steps", "step_size", "tol", "random_start", "init_radius", "grad_mode", "fd_eps",
                              "project_each_step"})


@dataclass(frozen=True)
class AttackSpec:
    """One attack by name: its class (``robust_rl.attacks.<module>.<cls>``, imported on first use), whether its
    budget is a window budget, the options it drops silently, the option it cannot do without (with the
    error's message), and the settings of a fit or training that a threat's suite gives it besides its
    constructor's keywords."""

    name: str
    module: str
    cls: str
    windowed: bool
    ignores: frozenset[str] = frozenset({"paper_code"})
    requires: tuple[str, str] | None = None
    fit_options: frozenset[str] = field(default_factory=frozenset)

    def load(self) -> type[Attack]:
        """The attack class (ImportError when its module is not in this installation)."""
        return getattr(importlib.import_module(f"robust_rl.attacks.{self.module}"), self.cls)

    def keywords(self) -> set[str]:
        """The constructor's named arguments; a ``**kwargs`` passed on to a base class adds the base's names."""
        return _keywords(self.load())


REGISTRY: dict[str, AttackSpec] = {spec.name: spec for spec in (
    AttackSpec("random", "random_attack", "RandomAttack", windowed=False, ignores=GRADIENT_OPTIONS),
    AttackSpec("mas", "mas", "MAS", windowed=False),
    AttackSpec("las", "las", "LAS", windowed=True),
    AttackSpec("universal", "universal", "UniversalAttack", windowed=True,
               ignores=GRADIENT_OPTIONS | {"paper_code"},
               requires=("pattern", "attack 'universal' needs a pattern; fit one with robust_rl.eval.universal_fit."
                                    "fit_universal (the CLI fits it for --attack universal)"),
               fit_options=frozenset({"period", "population", "iterations", "elite_frac", "fit_episodes",
                                      "fit_max_steps", "fit_seed"})),
    AttackSpec("learned", "learned", "LearnedAttack", windowed=True, ignores=GRADIENT_OPTIONS | {"paper_code"},
               requires=("adversary", "attack 'learned' needs an adversary: pass --adversary DIR (a folder or zip "
                                      "written by `robust-rl adversary train`)"),
               fit_options=frozenset({"timesteps", "train_seed"})),
    AttackSpec("plan", "plan", "PlanAttack", windowed=True),
)}
ATTACK_NAMES = ("none", "random", "mas", "las", "universal", "learned", "plan")


def is_windowed(name: str) -> bool:
    """Whether attack ``name``'s budget is the window budget B (False for the per-step attacks and ``none``)."""
    spec = REGISTRY.get(str(name).lower())
    return spec is not None and spec.windowed


def make_attack(name: str, *, budget: float | None = None, horizon: int | None = None, spatial="l2",
                temporal="l2", step_temporal: float | int | str = 1, **kwargs) -> Attack | None:
    """Build an attack by name (``none`` gives None); see the module doc for how ``budget`` is read.

    Windowed attacks get ``budget`` = B, ``horizon`` H (default ``DEFAULT_HORIZON``) and both norms. For
    ``random``/``mas``, ``budget`` is the per-step b — unless ``horizon`` is given, in which case
    b = B / H^{1/p_t} with p_t = ``step_temporal`` (default 1: b = B / H). ``kwargs``: the attack's options."""
    key = str(name).lower()
    if key not in ATTACK_NAMES:
        raise UserError(f"unknown attack {name!r}; use one of {', '.join(ATTACK_NAMES)}")
    if key == "none":
        return None
    if budget is None:
        raise UserError(f"attack {key!r} needs a budget (e.g. --budget 4)")
    spec = REGISTRY[key]
    if spec.requires is not None and kwargs.get(spec.requires[0]) is None:
        raise UserError(spec.requires[1])
    kwargs = {k: v for k, v in kwargs.items() if k not in spec.ignores}
    cls = spec.load()
    if spec.windowed:
        return cls(budget=budget, horizon=DEFAULT_HORIZON if horizon is None else horizon, spatial_p=spatial,
                   temporal_p=temporal, **kwargs)
    if horizon is not None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise UserError(f"horizon must be an integer >= 1, got {horizon!r}")
        budget = step_budget(check_budget(budget), horizon, step_temporal)
    return cls(budget=budget, spatial_p=spatial, **kwargs)


def _keywords(cls) -> set[str]:
    params = inspect.signature(cls.__init__).parameters
    names = {n for n, p in params.items() if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        for base in cls.__mro__[1:]:
            if "__init__" in vars(base) and base.__name__ != "Attack":
                names |= _keywords(base)
                break
    return names
