"""Adversarial training: the in-loop adversary VecEnv, its callbacks, recipes and the resumable runner.

Floors inside the package, each importing only those below it, at the top of the module: ``adversarial``
(the VecEnv wrapper and the attack it holds) < ``callbacks`` (steer it, evaluate robustness) <
``alternating`` (ATLA-style training) < ``wiring`` (which wrapper and callbacks a config asks for) <
``runner`` (a recipe -> a run folder).
"""

from robust_rl.train.adversarial import (
    ADVERSARY_KEYS,
    AdversarialActionVecEnv,
    MirrorVecEnv,
    build_attack,
    find_adversary,
)
from robust_rl.train.callbacks import (
    AdversarialTrainingCallback,
    RobustEvalCallback,
    live_victim,
)
from robust_rl.train.recipes import RecipeError, resolve_recipe, split_recipe
from robust_rl.train.runner import build_vec_env, train
from robust_rl.train.wiring import adversary_callbacks, wrap_adversary

__all__ = ["ADVERSARY_KEYS", "AdversarialActionVecEnv", "AdversarialTrainingCallback", "MirrorVecEnv",
           "RecipeError", "RobustEvalCallback", "adversary_callbacks", "build_attack", "build_vec_env",
           "find_adversary", "live_victim", "resolve_recipe", "split_recipe", "train", "wrap_adversary"]
