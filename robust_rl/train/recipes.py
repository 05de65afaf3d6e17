"""Training recipes: YAML keyed by env id with a ``default:`` fallback (rl-zoo style), plain values only.

A recipe file ``train/<algo>.yaml`` looks like::

    default:               # merged under every env entry
      policy: MlpPolicy
    LunarLanderContinuous-v3:
      n_timesteps: 1000000
      n_envs: 16
      learning_rate: 3.0e-4               # or {schedule: linear, initial: 3.0e-4}
      policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, activation_fn: tanh}

An ``adversary:`` block (and each of its ``eval_attacks``) may name a threat model, ``threat: action-l2l2-h5``
(attacks/<name>.yaml or a path): it sets ``horizon``, ``spatial``, ``temporal`` (which must then not be given
too) and, for random/MAS, the per-step budget rule of the threat (b = B / H^(1/p_t), or B/H); ``budget``
stays the window budget B.

A threat of another kind (``threat: pr-mdp``, ``nr-mdp``, ``faults``, ``coupled``; ``robust_rl.attacks.kinds``)
puts that kind's suite attack in the loop, built by the evaluator's own factory
(``robust_rl.eval.kind_search.build_kind_attack``): ``attack`` is one of its suite (default ``random``: for
the takeover kinds a uniform ā; ``universal``: the worst constant ā, worst fault or coupled δ, fitted
against the learner at training start and every ``refit_freq`` steps; ``learned``: coupled only, with
``adversary: <folder>``), ``budget`` is the kind's grid value (α in [0, 1], ε, a fault's severity, checked
here), and a faults block names its ``fault``. The block keeps ``threat`` and gains ``kind`` and ``env_id``;
``horizon``, ``spatial``, ``temporal``, ``per_step_from_window``, ``steps``, ``step_size``, ``hold``,
``radius`` and ``atla`` are errors there (the threat file's suite holds the options).

Keys and types are checked by JSON Schemas (``recipe_schema``): keys that are not the runner's own must be
keyword arguments of the algorithm's constructor; anything else is an error naming the key. Nothing is ``eval``-ed:
activation functions are names from a fixed table, schedules are small mappings.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from robust_rl.errors import UserError
from robust_rl.spec_schema import problem, shown
from robust_rl.train.recipe_schema import ACTIVATIONS, RECIPE_FILE_SCHEMA, RUNNER_KEYS, entry_schema_for

__all__ = ["ACTIVATIONS", "RUNNER_KEYS", "LinearSchedule", "RecipeError", "expand_kind", "expand_threat",
           "load_recipe_file", "policy_kwargs", "resolve_recipe", "schedule", "split_recipe"]

class RecipeError(UserError):
    """A recipe file or entry is malformed; the message names the key and the fix."""


def load_recipe_file(path: str | Path) -> dict[str, Any]:
    """A recipe file's mapping: a path, a shipped recipe's name (``ppo``) or ``train/<file>`` from anywhere."""
    from robust_rl.specs import find_spec, shipped_names

    given, path = str(path), find_spec("train", path)
    if not path.is_file():
        raise RecipeError(f"recipe file {given!r} does not exist; give a path or one of the shipped recipes: "
                          f"{', '.join(shipped_names('train'))} (train/<name>.yaml)")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RecipeError(f"recipe file {str(path)!r} is not valid YAML: {exc}".splitlines()[0]) from None
    bad = problem(data, RECIPE_FILE_SCHEMA, label="key")
    if bad is not None:
        raise RecipeError(f"recipe {shown(path)}: {bad}")
    return data


def resolve_recipe(path: str | Path, env_id: str, *, adversary: dict[str, Any] | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id``: the ``default:`` entry updated by the env's own entry.

    ``adversary`` (the CLI's ``--adversary/--adv-*/--threat``) updates the recipe's ``adversary:`` block
    *before* its ``threat:`` is expanded, so a threat model (the recipe's or the override's) sets the horizon,
    the norms and the per-step rule of the attack actually trained against."""
    data = load_recipe_file(path)
    entry = data.get(env_id)
    if entry is None and "default" not in data:
        known = ", ".join(k for k in data if k != "default")
        raise RecipeError(f"recipe {str(path)!r} has no entry for {env_id!r} and no 'default:'; known: {known}")
    merged: dict[str, Any] = copy.deepcopy(data.get("default") or {})
    for key, value in (entry or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    merged.setdefault("algo", Path(path).stem)
    if adversary:
        block = dict(merged.get("adversary") or {})
        if "threat" in adversary:  # the override's threat replaces what the recipe's block fixed by hand
            for key in ("horizon", "spatial", "temporal", "per_step_from_window"):
                block.pop(key, None)
        merged["adversary"] = {**block, **adversary}
    if isinstance(merged.get("adversary"), dict):
        merged["adversary"] = expand_threat(merged["adversary"], "adversary", env_id=env_id)
    return merged


#: Keys of an adversary block that a threat of another kind does not take (its suite holds the options).
KIND_REFUSED = ("horizon", "spatial", "temporal", "per_step_from_window", "steps", "step_size", "hold", "radius",
                "atla")


def expand_threat(block: dict[str, Any], where: str = "adversary", *, env_id: str | None = None) -> dict[str, Any]:
    """An adversary block with ``threat:`` replaced by the threat model's horizon and norms (see the doc); a
    threat of another kind is checked and kept (``expand_kind``). ``env_id``: the env trained on (a kind block
    records it: coupled and faults attacks depend on it)."""
    out = dict(block)
    if isinstance(out.get("eval_attacks"), list):
        out["eval_attacks"] = [expand_threat(a, f"{where}.eval_attacks[{i}]", env_id=env_id)
                               if isinstance(a, dict) else a for i, a in enumerate(out["eval_attacks"])]
    if out.get("threat") is None:
        out.pop("threat", None)
        return out
    if out.get("kind"):  # expanded already (a kind block keeps its threat)
        return out
    from robust_rl.attacks.threat import load_threat

    name = out["threat"]
    try:
        threat = load_threat(str(name))
    except (UserError, FileNotFoundError) as exc:
        raise RecipeError(f"{where}.threat: {str(exc).splitlines()[0]}") from None
    if getattr(threat, "kind", None):
        return expand_kind(out, threat, where, env_id=env_id)
    out.pop("threat")
    clash = sorted(k for k in ("horizon", "spatial", "temporal", "per_step_from_window") if k in out)
    if clash:
        raise RecipeError(f"{where}: keys {clash} are set by 'threat: {name}'; remove them")
    if threat.relative:
        raise RecipeError(f"{where}.threat: {name} has relative budgets; adversary blocks take absolute ones")
    out.update(horizon=threat.horizon, spatial=threat.spatial, temporal=threat.temporal)
    attack = str(out.get("attack", "las")).lower()
    if attack in ("random", "mas") and "budget" in out:  # the per-step cap of the threat's rule
        out.update(budget=threat.step_cap(float(out["budget"])), per_step_from_window=False)
    return out


def expand_kind(block: dict[str, Any], threat, where: str = "adversary", *, env_id: str | None = None) -> dict:
    """A block naming a threat of another kind, checked (module doc): ``attack`` in its suite, ``budget`` in
    its range, ``fault`` for faults; ``kind`` and ``env_id`` added. Errors are one line naming the value."""
    from robust_rl.attacks.faults import FAULTS
    from robust_rl.attacks.kinds import PARAMETER, SUITES, WHY_NOT, check_grid

    out, kind, name = dict(block), threat.kind, block["threat"]
    bad = sorted(k for k in KIND_REFUSED if k in out)
    if bad:
        raise RecipeError(f"{where}: key(s) {bad} do not apply to 'threat: {name}' (a {kind} threat: its suite "
                          "holds the attack's options); remove them")
    attack = str(out.get("attack", "random")).lower()
    if attack not in SUITES[kind]:
        raise RecipeError(f"{where}.attack: {attack!r} does not apply to {kind} ({WHY_NOT[kind]}); use "
                          f"{', '.join(a for a in SUITES[kind] if a != 'learned' or kind == 'coupled')}")
    if attack == "plan":
        raise RecipeError(f"{where}.attack: plan under {kind} plans on exact copies of each env with the victim "
                          "frozen, which the training loop does not give it; use random or universal")
    if attack == "learned" and (kind != "coupled" or out.get("adversary") is None):
        trainer = "fault_adversary" if kind == "faults" else "takeover_adversary"
        fix = ("give 'adversary: <folder>' (a per-step adversary trained for the cap b)" if kind == "coupled" else
               f"its adversary is trained against a frozen agent (robust_rl.train.{trainer}), not alongside a "
               "learning one")
        raise RecipeError(f"{where}.attack: learned under {kind}: {fix}; or use random or universal")
    if attack != "learned" and out.get("adversary") is not None:
        raise RecipeError(f"{where}.adversary is for attack learned, not {attack!r}; remove it")
    fault = out.get("fault")
    if kind == "faults":
        if fault not in FAULTS:
            raise RecipeError(f"{where}.fault: bad value {fault!r}; a faults threat needs one of {', '.join(FAULTS)}")
        if env_id is not None and env_id in threat.budgets and fault not in threat.budgets[env_id]:
            raise RecipeError(f"{where}.fault: threat {threat.name!r} has no {fault!r} grid for {env_id}; use one of "
                              f"{', '.join(threat.budgets[env_id])}")
        if out.get("curriculum_steps"):
            raise RecipeError(f"{where}.curriculum_steps: a fault's severity does not scale; remove it")
    elif fault is not None:
        raise RecipeError(f"{where}.fault applies to a faults threat only, not {kind}; remove it")
    if "budget" not in out:
        raise RecipeError(f"{where}: a {kind} adversary needs 'budget:' (its {PARAMETER[kind]}, e.g. a value of the "
                          f"threat's grid)")
    what = f"{where}.budget ({kind} {PARAMETER[kind]}" + (f" of {fault})" if fault else ")")
    try:
        budget = check_grid(kind, [out["budget"]], what, fault)[0]
    except UserError as exc:
        raise RecipeError(str(exc).splitlines()[0]) from None
    if kind in ("faults", "coupled") and env_id is None:
        raise RecipeError(f"{where}: a {kind} adversary depends on the env; expand it with env_id=...")
    if kind == "coupled" and env_id not in threat.params["step_bound"]:
        raise RecipeError(f"{where}.threat: {name} has no step_bound for {env_id}; add one to the threat file")
    if kind == "faults" and env_id not in threat.budgets:
        raise RecipeError(f"{where}.threat: {name} has no faults grid for {env_id}; add one to the threat file")
    out.update(attack=attack, budget=budget, kind=kind, threat=str(threat.source or name))
    if env_id is not None:
        out["env_id"] = env_id
    return out


def schedule(value: Any, key: str) -> float | Callable[[float], float]:
    """A constant, or ``{schedule: linear, initial: x[, final: y]}`` as an SB3 progress schedule."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, dict) and value.get("schedule") == "linear" and "initial" in value:
        initial, final = float(value["initial"]), float(value.get("final", 0.0))
        return LinearSchedule(initial, final)
    raise RecipeError(f"{key}: expected a number or {{schedule: linear, initial: x}}, got {value!r}")


class LinearSchedule:
    """SB3 schedule: ``progress_remaining`` goes 1 -> 0; the value goes initial -> final. Picklable."""

    def __init__(self, initial: float, final: float = 0.0):
        self.initial, self.final = initial, final

    def __call__(self, progress_remaining: float) -> float:
        return self.final + progress_remaining * (self.initial - self.final)

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial}, {self.final})"


def policy_kwargs(raw: dict[str, Any] | None) -> dict[str, Any]:
    """``policy_kwargs`` with ``activation_fn`` (a name of ``ACTIVATIONS``, checked by ``split_recipe``'s schema)
    as its ``torch.nn`` class."""
    import torch.nn as nn

    out = dict(raw or {})
    act = out.get("activation_fn")
    if act is not None:
        out["activation_fn"] = getattr(nn, ACTIVATIONS[act])
    return out


def split_recipe(recipe: dict[str, Any], algo_cls: type) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a resolved recipe into (runner options, algorithm kwargs), every key and type checked by the entry
    schema of ``algo_cls`` (``recipe_schema.entry_schema_for``: the runner's keys and the constructor's)."""
    allowed = set(inspect.signature(algo_cls.__init__).parameters) - {"self", "env", "policy_kwargs"}
    bad = problem(recipe, entry_schema_for(allowed, algo_cls.__name__), label="recipe key")
    if bad is not None:
        raise RecipeError(bad)
    runner, algo_kwargs = {}, {}
    for key, value in recipe.items():
        if key in RUNNER_KEYS:
            runner[key] = value
        elif key == "policy_kwargs":
            algo_kwargs[key] = policy_kwargs(value)
        else:  # the schema admits only the constructor's own keys here
            if key in ("learning_rate", "clip_range", "clip_range_vf") and value is not None:
                value = schedule(value, key)
            algo_kwargs[key] = value
    return runner, algo_kwargs
