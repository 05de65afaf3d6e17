"""robust_rl.train is a regular package with public names, and adversarial -> callbacks has no import circle."""

import ast
from pathlib import Path

import pytest
import yaml

import robust_rl.train as train_pkg

TRAIN = Path(train_pkg.__file__).parent


def _train_imports(path: Path) -> list[tuple[str, bool]]:
    """(module, at top level) for every import of a robust_rl.train module in ``path``."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("robust_rl.train"):
            found.append((node.module, id(node) in top))
    return found


def test_public_names():
    from robust_rl.train import AdversarialActionVecEnv, AdversarialTrainingCallback, RobustEvalCallback
    from robust_rl.train.adversarial import AdversarialActionVecEnv as A
    from robust_rl.train.callbacks import AdversarialTrainingCallback as B
    from robust_rl.train.callbacks import RobustEvalCallback as C

    assert (AdversarialActionVecEnv, AdversarialTrainingCallback, RobustEvalCallback) == (A, B, C)
    assert train_pkg.__file__.endswith("__init__.py")  # not a namespace package
    for name in train_pkg.__all__:
        assert hasattr(train_pkg, name), name


def test_no_import_circle():
    # adversarial.py never imports callbacks (only recipes, the parser below it, at the top); callbacks imports
    # adversarial once, at the top (no lazy imports)
    assert _train_imports(TRAIN / "adversarial.py") == [("robust_rl.train.recipes", True)]
    assert _train_imports(TRAIN / "callbacks.py") == [("robust_rl.train.adversarial", True)]
    # and the package's import graph, lazy imports included, has no cycle at all (floors, not circles)
    graph = {p.stem: {m.rsplit(".", 1)[-1] for m, _top in _train_imports(p) if m != "robust_rl.train"}
             for p in TRAIN.glob("*.py") if p.stem != "__init__"}
    state: dict[str, int] = {}

    def visit(node, path):
        if state.get(node) == 1:
            raise AssertionError(f"import cycle in robust_rl.train: {' -> '.join([*path, node])}")
        if state.get(node) == 2:
            return
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            visit(dep, [*path, node])
        state[node] = 2

    for node in sorted(graph):
        visit(node, [])


def _shipped_recipes():
    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "train").glob("*.yaml")) + sorted((root / "results").glob("*/*.yaml"))
    out = []
    for path in files:
        data = yaml.safe_load(path.read_text())
        if not isinstance(data, dict) or not any(k for k in data if k != "default" and isinstance(data[k], dict)):
            continue  # not a recipe (a run's config.yaml or another record)
        if "default" not in data and not any("algo" in v for v in data.values() if isinstance(v, dict)):
            continue
        out += [(path, env) for env in data if env != "default"]
    return out


@pytest.mark.parametrize("path,env_id", _shipped_recipes(), ids=lambda x: getattr(x, "name", x))
def test_every_shipped_recipe_entry_resolves_and_validates(path, env_id):
    """Each env entry of every recipe in train/ (and the recipes kept beside results) resolves, splits into
    runner options and algorithm arguments with every key in exactly one of them, and its adversary block
    builds the attack it names with the budget it gives (ATLA blocks: their options, defaults filled in), so a
    recipe the docs point to cannot rot unnoticed."""
    import inspect

    from robust_rl.agents.registry import algo_class
    from robust_rl.attacks.base import Attack
    from robust_rl.train.adversarial import build_attack
    from robust_rl.train.alternating import ATLA_DEFAULTS, atla_options, is_alternating
    from robust_rl.train.recipes import RUNNER_KEYS, resolve_recipe, split_recipe

    recipe = resolve_recipe(path, env_id)
    cls = algo_class(recipe["algo"])
    runner, kwargs = split_recipe(recipe, cls)
    assert set(runner) | set(kwargs) == set(recipe) and not set(runner) & set(kwargs)
    assert set(runner) <= set(RUNNER_KEYS)
    assert set(kwargs) <= set(inspect.signature(cls.__init__).parameters)
    adv = runner.get("adversary")
    if not adv:
        return
    if is_alternating(adv):
        opts = atla_options(adv)
        assert set(opts) == set(ATLA_DEFAULTS)
        assert all(opts[k] == v for k, v in (adv.get("atla") or {}).items() if not isinstance(v, dict))
        return
    name = str(adv.get("attack", "las")).lower()
    if name == "learned":  # needs a trained adversary on disk; its block is checked when training starts
        return
    attack = build_attack({k: v for k, v in adv.items() if k not in (
        "prob", "warmup_steps", "curriculum_steps", "curriculum_start", "eval_attacks", "eval_freq",
        "eval_episodes", "best_metric")})
    from robust_rl.train.adversarial import UnfittedAttack

    if isinstance(attack, UnfittedAttack):  # a universal pattern of another threat kind: fitted when training starts
        assert name == "universal" and "universal" in attack.config()["unfitted"]
        assert attack.budget == pytest.approx(float(adv["budget"]))
        return
    assert isinstance(attack, Attack) and attack.config()["attack"] == name
    if name == "las":  # the window budget B as given (random/MAS may take the per-step b = B / H)
        assert attack.budget == pytest.approx(float(adv["budget"]))
