"""``robust-rl attack``: success path with --json, and one-line exit-2 errors for bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robust_rl.cli import main


def _attack(agent, *extra, env="Pendulum-v1"):
    return ["attack", "--agent", str(agent), "--env", env, "--episodes", "2", "--no-progress", *extra]


def test_attack_writes_json_and_prints_a_table(tiny_models, tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(_attack(tiny_models("ppo", "Pendulum-v1"), "--attack", "las", "--budget", "1", "--horizon", "3",
                        "--steps", "3", "--json", str(out)))
    assert code == 0
    data = json.loads(out.read_text())
    assert set(data) >= {"mean_return", "episodes", "config"}
    assert len(data["episodes"]) == 2
    for ep in data["episodes"]:
        assert set(ep) >= {"seed", "return", "length", "spent_l1", "spent_l2"}
        assert ep["max_window_norm"] <= 1.0 + 1e-9
    assert data["mean_return"] == pytest.approx(sum(e["return"] for e in data["episodes"]) / 2)
    assert data["config"]["attack"]["attack"] == "las" and data["config"]["attack"]["horizon"] == 3
    printed = capsys.readouterr().out
    assert "las" in printed and "mean" in printed


def test_mas_with_horizon_uses_b_equals_B_over_sqrt_H(tiny_models, tmp_path):
    """--budget is the window budget B; MAS's per-step cap is the threat models' b = B / H^(1/p_t) (l2: B/√H)."""
    out = tmp_path / "m.json"
    assert main(_attack(tiny_models("ppo", "Pendulum-v1"), "--attack", "mas", "--budget", "3", "--horizon", "5",
                        "--steps", "2", "--json", str(out))) == 0
    data = json.loads(out.read_text())
    b = 3 / 5 ** 0.5
    assert data["config"]["attack"]["budget"] == pytest.approx(b)
    assert all(ep["max_window_norm"] <= b + 1e-9 for ep in data["episodes"])


@pytest.mark.parametrize("extra,match", [
    (["--attack", "las", "--budget", "-1"], "budget must be >= 0"),
    (["--attack", "las", "--budget", "nan"], "must be finite"),
    (["--attack", "las", "--budget", "1", "--horizon", "0"], "positive integer"),
    (["--attack", "pgd", "--budget", "1"], "unknown attack 'pgd'"),
    (["--attack", "las", "--budget", "1", "--spatial", "l7"], "unsupported norm 'l7'"),
    (["--attack", "las", "--budget", "1", "--temporal", "linf"], "--temporal"),
    (["--attack", "las"], "needs --budget"),
])
def test_bad_attack_arguments_exit_2_with_one_line(tiny_models, capsys, extra, match):
    code = main(_attack(tiny_models("ppo", "Pendulum-v1"), *extra))
    err = capsys.readouterr().err
    assert code == 2
    assert match in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_agent_and_env_exit_2(tiny_models, tmp_path, capsys):
    corrupt = tmp_path / "bad.zip"
    corrupt.write_bytes(b"garbage")
    cases = [
        (["attack", "--agent", str(tmp_path / "nope.zip"), "--env", "Pendulum-v1", "--budget", "1"], "not found"),
        (["attack", "--agent", str(corrupt), "--env", "Pendulum-v1", "--budget", "1"], "not a valid SB3 model"),
        (_attack(tiny_models("ppo", "Pendulum-v1"), "--budget", "1", env="Hopper-v9"), "unknown env id"),
        (_attack(tiny_models("ppo", "Pendulum-v1"), "--budget", "1", env="LunarLanderContinuous-v3"),
         "expects observations of shape"),
        (_attack(tiny_models("ppo", "CartPole-v1"), "--budget", "1", env="CartPole-v1"), "continuous Box"),
        (["attack", "--agent", "zoo:no-such-agent", "--env", "Pendulum-v1", "--budget", "1"], "no zoo agent"),
    ]
    for argv, match in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1, err


def test_argparse_errors_exit_2(capsys):
    assert main(["attack", "--env", "Pendulum-v1"]) == 2  # --agent missing
    assert "--agent" in capsys.readouterr().err


def test_console_script_prints_no_traceback(tiny_models):
    exe = shutil.which("robust-rl") or str(__import__("pathlib").Path(sys.executable).parent / "robust-rl")
    proc = subprocess.run([exe, *_attack(tiny_models("ppo", "Pendulum-v1"), "--budget", "-2")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "budget must be >= 0" in proc.stderr


def test_report_prints_median_per_cell_and_the_html_path(tmp_path, capsys):
    """`make demo` ends with `robust-rl report`: a console summary (stderr) of every cell's median return, equal
    to the report's cells table, and the HTML report's path; stdout stays the Markdown report's path."""
    import pandas as pd

    sys.path.insert(0, str(Path(__file__).parent))
    from test_report import _results, make_sweep

    root = make_sweep(tmp_path / "s", results=_results(small=True))
    assert main(["report", str(root)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == str(root / "report" / "report.md")
    cells = pd.read_csv(root / "report" / "tables" / "cells.csv", keep_default_na=False)
    for median in cells["median"]:
        assert f"{median:.1f}" in captured.err
    assert "nominal" in captured.err
    assert captured.err.strip().splitlines()[-1] == f"HTML report: {root / 'report' / 'report.html'}"
    assert (root / "report" / "report.html").is_file()
    assert main(["report", "--quiet", str(root)]) == 0
    assert capsys.readouterr().err == ""


def test_best_needs_an_rl_zoo_folder_and_env_is_required_without_one(tiny_models, capsys):
    agent = str(tiny_models("ppo", "Pendulum-v1"))
    assert main(["attack", "--agent", agent, "--best", "--env", "Pendulum-v1", "--attack", "none"]) == 2
    assert "needs an rl-zoo run folder" in capsys.readouterr().err
    assert main(["attack", "--agent", agent, "--attack", "none"]) == 2
    err = capsys.readouterr().err
    assert "--env is required" in err and len(err.strip().splitlines()) == 1
