"""robust_rl.train is a regular package with public names, and adversarial -> callbacks has no import circle."""

import ast
from pathlib import Path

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
    # adversarial.py never imports callbacks; callbacks imports adversarial once, at the top (no lazy imports)
    assert _train_imports(TRAIN / "adversarial.py") == []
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
