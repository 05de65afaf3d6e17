"""One error type for bad input: ``UserError`` (and missing/unreadable user paths) exit 2 with one line; any other
exception, a plain ``ValueError`` included, is a bug and keeps its traceback."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from robust_rl.cli import BUG_HINT, build_parser, main
from robust_rl.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "robust_rl"
BROADCAST = "operands could not be broadcast together with shapes (3,) (4,)"


# -- (a) a bug inside a command is not "bad input" ----------------------------------------------------------
@pytest.fixture(autouse=True)
def _subcommands_imported():
    """Import every subcommand before a test patches a library function, so no module binds the patch by name."""
    build_parser()


def _grid_with_threat(tmp_path: Path) -> Path:
    grid = tmp_path / "grid.yaml"
    grid.write_text("threat: action-l2l2-h5\nagents: [zoo:ppo-Hopper-v5]\nattacks: [none]\nepisodes: 1\n")
    return grid


def _broadcast_bug(*args, **kwargs):
    raise ValueError(BROADCAST)


def test_a_numpy_error_inside_a_command_propagates_with_its_traceback(tmp_path, monkeypatch, capsys):
    """``load_grid`` -> ``load_threat`` sits inside a boundary that turns input errors into a GridError (exit 2);
    a plain ValueError from below must get through it and through ``main`` untouched."""
    import robust_rl.attacks.threat as threat

    monkeypatch.setattr(threat, "load_threat", _broadcast_bug)
    with pytest.raises(ValueError, match="operands could not be broadcast") as info:
        main(["sweep", str(_grid_with_threat(tmp_path)), "--out", str(tmp_path / "out"), "--no-progress"])
    assert not isinstance(info.value, UserError)
    assert BUG_HINT in getattr(info.value, "__notes__", [])
    assert "robust-rl: error:" not in capsys.readouterr().err  # not printed as bad input


def test_a_plain_value_error_of_a_subcommand_is_not_exit_2(monkeypatch, capsys):
    import robust_rl.leaderboard.entry as entry

    monkeypatch.setattr(entry, "load_entry", _broadcast_bug)
    with pytest.raises(ValueError, match="operands could not be broadcast"):
        main(["leaderboard", "compare", "a.json", "b.json"])
    assert "robust-rl: error:" not in capsys.readouterr().err


def test_a_the_console_script_prints_the_traceback_and_exits_1(tmp_path):
    """What a user sees: the traceback, the bug hint after it, exit status 1 (not 2)."""
    code = (
        "import sys\n"
        "import robust_rl.attacks.threat as t\n"
        f"def bug(*a, **k):\n    raise ValueError({BROADCAST!r})\n"
        "t.load_threat = bug\n"
        "from robust_rl.cli import main\n"
        f"sys.exit(main(['sweep', {str(_grid_with_threat(tmp_path))!r}, '--out', {str(tmp_path / 'o')!r}]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback (most recent call last)" in proc.stderr
    assert f"ValueError: {BROADCAST}" in proc.stderr
    assert "please report" in proc.stderr
    assert "robust-rl: error:" not in proc.stderr


@pytest.mark.parametrize("exc", [FileNotFoundError(2, "No such file or directory", "nope.json"),
                                 IsADirectoryError(21, "Is a directory", "adir"),
                                 PermissionError(13, "Permission denied", "locked.json")])
def test_a_path_errors_of_user_files_are_one_line_exit_2(monkeypatch, capsys, exc):
    import robust_rl.leaderboard.entry as entry

    def raise_it(*args, **kwargs):
        raise exc

    monkeypatch.setattr(entry, "load_entry", raise_it)
    assert main(["leaderboard", "compare", "a.json", "b.json"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and exc.filename in err and "Traceback" not in err


# -- (b) typical bad inputs: exit 2, one line naming the value ----------------------------------------------
def _bad_inputs(tmp_path: Path) -> list[tuple[str, list[str], str]]:
    """(case, argv, the value its one line must name); files under ``tmp_path`` are written by the test."""
    corrupt, grid = tmp_path / "corrupt.json", tmp_path / "grid.yaml"
    hopper = ["attack", "--agent", "zoo:ppo-Hopper-v5", "--env", "Hopper-v5", "--episodes", "1", "--no-progress"]
    return [
        ("wrong zoo id", ["attack", "--agent", "zoo:no-such-agent", "--env", "Hopper-v5", "--budget", "1"],
         "'no-such-agent'"),
        ("negative budget", [*hopper, "--attack", "las", "--budget", "-1"], "-1"),
        ("NaN budget", [*hopper, "--attack", "las", "--budget", "nan"], "nan"),
        ("zero cpu budget", ["train", "ppo", "--env", "Pendulum-v1", "--cpu-budget", "0",
                             "--out", str(tmp_path / "runs")], "got 0"),
        ("unknown attack", [*hopper, "--attack", "pgd", "--budget", "1"], "'pgd'"),
        ("corrupt entry JSON", ["leaderboard", "compare", str(corrupt), str(corrupt)], "corrupt.json"),
        ("unknown env id", ["adversary", "train", "--victim", "zoo:ppo-Hopper-v5", "--env", "Hopper-v9",
                            "--budget", "1", "--out", str(tmp_path / "adv")], "'Hopper-v9'"),
        ("bad grid key", ["sweep", str(grid), "--out", str(tmp_path / "sw")], "budgetz"),
        ("missing file", ["leaderboard", "verify", str(tmp_path / "missing.json")], "missing.json"),
        ("unknown threat", [*hopper, "--attack", "worst", "--threat", "no-such-threat"], "'no-such-threat'"),
    ]


CASES = [case[0] for case in _bad_inputs(Path("/nonexistent"))]


@pytest.mark.parametrize("case", CASES)
def test_b_bad_input_exits_2_with_one_line_naming_the_value(tmp_path, capsys, case):
    (tmp_path / "corrupt.json").write_text("{not json")
    (tmp_path / "grid.yaml").write_text("agents: [zoo:ppo-Hopper-v5]\nbudgetz: [1]\n")
    _, argv, named = next(c for c in _bad_inputs(tmp_path) if c[0] == case)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robust-rl: error:"), err
    assert named in lines[0] and "Traceback" not in err


# -- (c) static: no bare `raise ValueError(` outside an explicit allow-list ---------------------------------
#: (module path, enclosing function): reason. Internal invariants: no CLI command or input file reaches them
#: with a correct program, so when one fires it is a bug and its traceback must show. Each entry covers every
#: `raise ValueError(` in that function.
ALLOWED = {
    ("algos/naf_worst.py", "worst_case_delta"): "NaN in the critic's own P / offset, or a non-finite "
                                                  "maximiser: numerical failure of the learner",
    ("agents/obs_pipeline.py", "PipelineEnv.rr_restore"): "a snapshot our rollout code captured from another env",
    ("attacks/base.py", "Attack.perturb"): "the evaluation loop calls reset() first and passes (n, d) actions "
                                           "and sims",
    ("attacks/coupled.py", "project_coupled"): "shapes and finiteness of the inner attack's own δ",
    ("attacks/coupled_plan.py", "CoupledPlan.project"): "a CoupledPlan built outside coupled_plan (no outer attack)",
    ("attacks/executed.py", "TargetAttack._perturb"): "a subclass's _target returned the wrong shape",
    ("attacks/gradients.py", "gaussian_descend_row"): "a ball direction of the wrong size from our own caller",
    ("attacks/projections.py", "_check_finite"): "NaN/inf reaching a projection: the victim or the attack "
                                                 "diverged; the traceback shows where",
    ("attacks/projections.py", "project_lp_ball_np"): "NaN/inf reaching a projection (as _check_finite)",
    ("attacks/projections.py", "_project_l2_row"): "NaN/inf reaching a projection (as _check_finite)",
    ("attacks/projections.py", "project_mixed_ball"): "window tensors built by the attacks, wrong shape",
    ("attacks/projections.py", "project_mixed_ball_np"): "window arrays built by the attacks, wrong shape",
    ("envs/_numpy_loop.py", "policy_forward"): "the layer spec is extracted by our own code",
    ("envs/_server.py", "_serve_env"): "the env-server protocol: rollout before reset",
    ("envs/hybrid.py", "HybridExactEnv.rr_restore"): "a snapshot our rollout code captured from another env",
    ("envs/inprocess.py", "InProcessExactEnv.rr_restore"): "a snapshot our rollout code captured from another env",
    ("envs/mujoco_state.py", "restore_mujoco"): "a snapshot our rollout code captured from another model",
    ("envs/prev_action.py", "PrevActionEnv.rr_restore"): "a snapshot our rollout code captured from another env",
    ("envs/remote.py", "RemoteEnv.rr_restore"): "a snapshot our rollout code captured from another env",
    ("envs/replay.py", "ReplayExactEnv.rr_capture"): "capture before the first reset: call order of our loop",
    ("envs/rollout.py", "_forks"): "closed-loop look-ahead called without observations by our own caller",
    ("envs/snapshot.py", "VirtualRolloutMixin.rr_virtual_step"): "virtual step before begin: call order",
    ("stats/aggregate.py", "bootstrap_ci"): "a statistic callable of ours that does not reduce the last axis",
    ("stats/aggregate.py", "summarize"): "callers pass one cell's 1-D sample",
    ("leaderboard/entry.py", "ranked"): "callers group entries by track first",
    ("leaderboard/protocol.py", "robust_auc"): "the (budgets, seeds) table is built by summarise",
    ("leaderboard/score.py", "floored"): "returns are finite after entry validation",
    ("leaderboard/score.py", "nested_worst"): "table shapes built by protocol.summarise (which checks the "
                                              "entry's content with UserErrors first)",
    ("leaderboard/score.py", "success_rates"): "the (budgets, seeds) table is built by nested_worst",
    ("leaderboard/score.py", "grid_brackets"): "the worst-case table is built by nested_worst",
    ("leaderboard/score.py", "cascade_mask"): "the (attacks, seeds) table is built by summarise",
    ("leaderboard/score.py", "cascade_counts"): "the (attacks, seeds) table is built by summarise",
    ("leaderboard/submit.py", "_effort_result"): "effort cells are generated with the protocol's seeds",
    ("leaderboard/submit.py", "submit"): "the threat model's own YAML round trip",
    ("specs/__init__.py", "_check_kind"): "spec folder kinds are constants of the calling code",
    ("train/adversarial.py", "AdversarialActionVecEnv.refit"): "refit is only called for fitted attacks",
    ("train/alternating.py", "AlternatingCallback._on_training_start"): "the runner wires the population attack",
    ("train/callbacks.py", "AdversarialTrainingCallback._on_training_start"): "the runner wraps the env",
    ("train/distill.py", "collect_constant_demos"): "constants and the env come from train_adversary",
    ("train/distill.py", "behaviour_clone"): "demonstration arrays come from collect_*_demos",
}

#: Files another change is converting; their sites are listed in that change. Remove an entry when it lands.
PENDING: dict[str, str] = {}  # modules whose bad-input sites are still to convert (none now)


def _value_error_raises() -> list[tuple[str, str, int]]:
    """(module path under robust_rl/, dotted enclosing function, line) of every ``raise ValueError(...)``."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()

        def walk(node, qual, rel=rel):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    walk(child, [*qual, child.name])
                    continue
                if (isinstance(child, ast.Raise) and isinstance(child.exc, ast.Call)
                        and isinstance(child.exc.func, ast.Name) and child.exc.func.id == "ValueError"):
                    found.append((rel, ".".join(qual), child.lineno))
                walk(child, qual)

        walk(ast.parse(path.read_text(), filename=str(path)), [])
    return found


def test_c_bad_input_raises_user_error_not_value_error():
    stray = [f"robust_rl/{rel}:{line} ({func or 'module level'})" for rel, func, line in _value_error_raises()
             if (rel, func) not in ALLOWED and rel not in PENDING]
    assert not stray, ("raise UserError (robust_rl.errors) for bad input, or add the site to ALLOWED with the "
                       "reason no user can reach it:\n" + "\n".join(stray))


def test_c_the_allow_list_has_no_stale_entries():
    used = {(rel, func) for rel, func, _ in _value_error_raises()}
    assert not set(ALLOWED) - used, f"no raise ValueError left in {sorted(set(ALLOWED) - used)}; drop them"
    assert all(reason.strip() for reason in ALLOWED.values())


def test_c_the_scan_sees_a_bare_value_error(tmp_path, monkeypatch):
    """The check itself can fail: a module with a stray ``raise ValueError(`` is reported."""
    (tmp_path / "x.py").write_text("def f(v):\n    if v < 0:\n        raise ValueError(f'bad {v}')\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path)
    assert _value_error_raises() == [("x.py", "f", 3)]
    with pytest.raises(AssertionError, match="x.py:3"):
        test_c_bad_input_raises_user_error_not_value_error()


def test_c_error_classes_of_bad_input_are_user_errors():
    from robust_rl.cli import UsageError
    from robust_rl.eval.grid import GridError
    from robust_rl.security.sandbox import SandboxError
    from robust_rl.train.recipes import RecipeError

    for cls in (SandboxError, UsageError, GridError, RecipeError):
        assert issubclass(cls, UserError), cls
