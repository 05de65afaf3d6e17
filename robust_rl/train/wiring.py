"""Wiring an adversary config into training: the VecEnv wrapper and the callbacks it asks for.

The top of ``robust_rl.train``'s own floors: ``adversarial`` (the in-loop VecEnv and its attack) sits below
``callbacks`` (which steer it and evaluate robustness), ``alternating`` (ATLA-style training) builds on
both, and this module picks between them from a config, so no module imports one above it.
"""

from __future__ import annotations

from typing import Any

from robust_rl.train.adversarial import AdversarialActionVecEnv, build_attack
from robust_rl.train.alternating import alternating_callbacks, is_alternating, population_for
from robust_rl.train.callbacks import AdversarialTrainingCallback, RobustEvalCallback


def _expanded(cfg: dict[str, Any], env_id: str | None = None) -> dict[str, Any]:
    """``cfg`` with a ``threat:`` not yet expanded (a config built by hand, not by ``resolve_recipe``) expanded."""
    if cfg.get("threat") is None or cfg.get("kind"):
        return cfg
    from robust_rl.train.recipes import expand_threat

    return expand_threat(cfg, env_id=cfg.get("env_id", env_id))


def wrap_adversary(venv, cfg: dict[str, Any], *, seed: int = 0) -> AdversarialActionVecEnv:
    cfg = _expanded(cfg)
    attack = population_for(cfg, seed=seed) if is_alternating(cfg) else build_attack(cfg, seed=seed)
    return AdversarialActionVecEnv(venv, attack, prob=float(cfg.get("prob", 1.0)), seed=seed)


#: Keys of an adversary block that make up its attack (the default robust evaluation: the attack trained against).
ATTACK_KEYS = ("attack", "budget", "horizon", "spatial", "temporal", "steps", "step_size", "per_step_from_window",
               "adversary", "threat", "kind", "env_id", "fault")


def adversary_callbacks(cfg: dict[str, Any], *, env_id: str, seed: int, run_dir=None) -> list:
    """The callbacks of an adversary config: ``AdversarialTrainingCallback`` (schedule, ``adv/*``, the refits of
    a fitted kind attack) and ``RobustEvalCallback`` (``robust/*``, best model by the robust metric)."""
    cfg = _expanded(cfg, env_id)
    if is_alternating(cfg):  # 'learned' with no adversary given: train one in alternation (ATLA)
        return alternating_callbacks(cfg, env_id=env_id, seed=seed, run_dir=run_dir)
    callbacks = [AdversarialTrainingCallback(
        prob=float(cfg.get("prob", 1.0)), warmup_steps=int(cfg.get("warmup_steps", 0)),
        curriculum_steps=int(cfg.get("curriculum_steps", 0)), curriculum_start=float(cfg.get("curriculum_start", 0.25)),
        refit_freq=int(cfg.get("refit_freq", 0)),
        hparams={f"adv/{k}": v for k, v in cfg.items() if isinstance(v, (int, float, str, bool))})]
    eval_attacks = cfg.get("eval_attacks") or [{k: v for k, v in cfg.items() if k in ATTACK_KEYS}]
    callbacks.append(RobustEvalCallback(env_id, eval_attacks, eval_freq=int(cfg.get("eval_freq", 50_000)),
                                        episodes=int(cfg.get("eval_episodes", 5)), seed=seed + 20_000,
                                        best_metric=str(cfg.get("best_metric", "worst")), save_dir=run_dir))
    return callbacks
