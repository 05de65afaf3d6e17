"""robust_rl: action-space adversarial attacks on deep-RL agents, and training agents that resist them.

This top-level module stays import-light (no torch): the env servers that hold Box2D simulators import
``robust_rl.envs`` in small torch-free processes.
"""

__version__ = "0.1.0"


def code_version() -> dict[str, object]:
    """robust_rl's version and, when run from a git checkout, its commit and whether the tree was modified."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    info: dict[str, object] = {"version": __version__, "commit": None, "dirty": None}
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        if head.returncode == 0:
            info["commit"] = head.stdout.strip()
            status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, timeout=5)
            info["dirty"] = bool(status.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return info
