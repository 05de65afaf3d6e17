"""The wheel works anywhere: built from this tree, installed in a fresh venv, run from an empty directory.

The fresh venv sees the dependencies (torch, SB3, gymnasium, ...) through a ``.pth`` line naming this
interpreter's site-packages, so nothing is downloaded. A ``.pth`` line only adds a directory to ``sys.path``;
the ``.pth`` files inside it (the editable install's finder among them) are not run, so the checkout cannot
leak in, and the test asserts that ``robust_rl`` is imported from the new venv.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a wheel is built from; the copy keeps the links of robust_rl/specs/ (they point at these folders).
TREE = ("pyproject.toml", "README.md", "robust_rl", "attacks", "train", "eval")


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None, timeout: float = 120):
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, cmd))} exited {out.returncode}:\n{out.stdout}\n{out.stderr}"
    return out


def _build_and_install(tmp: Path) -> dict:
    """Build the wheel from a copy of the tree, install it in a fresh venv; return the paths and the env to run in."""
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in TREE:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, symlinks=True, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--disable-pip-version-check",
          "-q", "-w", str(tmp / "dist"), "."], cwd=src)
    (wheel,) = (tmp / "dist").glob("robust_rl-*.whl")

    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp).stdout.strip())
    (site / "deps-from-test-venv.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
          "--disable-pip-version-check", str(wheel)], cwd=tmp)
    empty = tmp / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return {"wheel": wheel, "venv": venv, "python": python, "empty": empty, "env": env}


def test_wheel_works_from_anywhere(tmp_path: Path) -> None:
    """One build and install (about 10 s), then three checks: the wheel holds the specs and the zoo, the installed
    package finds threat models and recipes by name, and the CLI attacks a zoo agent under the main track."""
    installed = _build_and_install(tmp_path)
    _ships_the_specs(installed)
    _finds_specs_by_name(installed)
    _attacks_a_zoo_agent_under_the_main_track(installed)


def _ships_the_specs(installed) -> None:
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    for kind in ("attacks", "train", "eval"):
        shipped = {f"robust_rl/specs/{kind}/{p.name}" for p in (ROOT / kind).glob("*.yaml")}
        assert shipped and shipped <= names, f"{kind}/ is missing from the wheel: {sorted(shipped - names)}"
    assert any(n.startswith("robust_rl/agents/zoo/ppo-LunarLanderContinuous-v3/") for n in names)


def _finds_specs_by_name(installed) -> None:
    code = ("import robust_rl, robust_rl.specs as s\n"
            "from robust_rl.attacks.threat import load_threat\n"
            "from robust_rl.train.recipes import load_recipe_file\n"
            "t = load_threat('action-l2l2-h5')\n"
            "assert load_threat('attacks/action-l2l2-h5.yaml') == t\n"
            "assert 'LunarLanderContinuous-v3' in load_recipe_file('ppo')\n"
            "assert 'LunarLanderContinuous-v3' in load_recipe_file('train/ppo.yaml')\n"
            "print(robust_rl.__file__); print(s.spec_folder('eval')); print(t.name, t.source)\n")
    out = _run([str(installed["python"]), "-c", code], cwd=installed["empty"], env=installed["env"]).stdout.split()
    venv = installed["venv"].resolve()
    assert Path(out[0]).resolve().is_relative_to(venv), f"robust_rl imported from {out[0]}, not the new venv"
    assert Path(out[1]).resolve().is_relative_to(venv) and (Path(out[1]) / "demo.yaml").is_file()
    assert out[2:] == ["action-l2l2-h5", "attacks/action-l2l2-h5.yaml"]


def _attacks_a_zoo_agent_under_the_main_track(installed) -> None:
    cli = installed["venv"] / "bin" / "robust-rl"
    out = _run([str(cli), "attack", "--agent", "zoo:ppo-LunarLanderContinuous-v3", "--env",
                "LunarLanderContinuous-v3", "--threat", "action-l2l2-h5", "--attack", "random", "--budget", "1",
                "--episodes", "1", "--no-progress", "--json", "result.json"],
               cwd=installed["empty"], env=installed["env"], timeout=180)
    assert "random" in out.stdout
    result = json.loads((installed["empty"] / "result.json").read_text())
    assert len(result["episodes"]) == 1 and math.isfinite(result["mean_return"])
    # the main track's per-step rule for random: b = B / sqrt(H) with H = 5, read from the shipped threat file
    assert result["config"]["attack"]["budget"] == pytest.approx(1 / math.sqrt(5))
