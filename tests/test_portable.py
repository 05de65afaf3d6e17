"""No machine-specific paths in committed files; the recorders make absolute paths portable."""

import re
from pathlib import Path

import pytest

from robust_rl._portable import portable_command, portable_path

REPO = Path(__file__).resolve().parent.parent
MACHINE = re.compile(r"(?<![\w.])/(?:work|tmp|root|home)/")


def test_portable_path_and_command(tmp_path):
    root = tmp_path / "repo"
    (root / "runs").mkdir(parents=True)
    assert portable_path(root / "runs" / "x", root) == "runs/x"
    assert portable_path("/elsewhere/sweeps/paper-lunarlander", root) == "paper-lunarlander"
    assert portable_path("eval/grid.yaml", root) == "eval/grid.yaml"
    cmd = f"robust-rl train train/ppo.yaml --out {root}/runs --tensorboard=/var/tb --name 'a b'"
    assert portable_command(cmd, root) == "robust-rl train train/ppo.yaml --out runs --tensorboard=tb --name 'a b'"


@pytest.mark.parametrize("pattern", ["README.md", "results/*/report.md", "results/*/report.html",
                                     "results/*/sweep.json", "robust_rl/agents/zoo/*/card.json"])
def test_committed_files_name_no_machine_paths(pattern):
    files = sorted(REPO.glob(pattern))
    if pattern == "README.md":
        assert files
    for f in files:
        hits = [m.group(0) for m in MACHINE.finditer(f.read_text(encoding="utf-8"))]
        assert not hits, f"{f.relative_to(REPO)} names machine-specific paths {hits[:3]}"
