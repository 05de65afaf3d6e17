"""Adversarial training: the in-loop adversary VecEnv, its callbacks, recipes and the resumable runner.

``adversarial`` (the VecEnv wrapper and the attack it holds) sits below ``callbacks`` (which steer it and
evaluate robustness); ``runner`` builds both from a recipe.
"""

from robust_rl.train.adversarial import (
    ADVERSARY_KEYS,
    AdversarialActionVecEnv,
    MirrorVecEnv,
    build_attack,
    find_adversary,
    wrap_adversary,
)
from robust_rl.train.callbacks import (
    AdversarialTrainingCallback,
    RobustEvalCallback,
    adversary_callbacks,
    live_victim,
)
from robust_rl.train.recipes import RecipeError, resolve_recipe, split_recipe
from robust_rl.train.runner import build_vec_env, train

__all__ = ["ADVERSARY_KEYS", "AdversarialActionVecEnv", "AdversarialTrainingCallback", "MirrorVecEnv",
           "RecipeError", "RobustEvalCallback", "adversary_callbacks", "build_attack", "build_vec_env",
           "find_adversary", "live_victim", "resolve_recipe", "split_recipe", "train", "wrap_adversary"]
