"""Environments with exact snapshots: ``make_env``, ``capture``, ``restore``, ``fork`` (torch-free)."""

from robust_rl.envs.make import SNAPSHOT_METHODS, make_env
from robust_rl.envs.registry import PAPER_ENVS, check_env_id, env_family
from robust_rl.envs.snapshot import capture, exact_layer, fork, restore, snapshot_method

__all__ = ["PAPER_ENVS", "SNAPSHOT_METHODS", "capture", "check_env_id", "env_family", "exact_layer", "fork",
           "make_env", "restore", "snapshot_method"]
