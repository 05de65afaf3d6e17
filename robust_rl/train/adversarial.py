"""The in-loop adversary: a ``VecEnvWrapper`` that perturbs the learner's actions before the envs see them.

SB3 calls ``env.step(actions)`` from inside ``learn()``; this wrapper sits directly on the raw envs (below
VecNormalize, so attacks see raw observations, like the evaluator) and replaces each attacked env's action
a by clip(a + δ, low, high). The learner's buffer keeps its own action a (its log-probability stays
correct); only the environment sees the perturbed one. Which episodes are attacked is drawn per episode
with probability ``prob`` (Tessler et al.'s probabilistic-robust MDP); the budget can be scaled by a
schedule. LAS looks ahead on exact copies of each sub-env (DummyVecEnv directly, SubprocVecEnv through
``env_method``), so training envs must come from ``robust_rl.envs.make_env``.

Per-step statistics go into ``info["adv"]``: attacked (bool), delta_l2, delta_l1, clip_loss, budget.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import Attack, apply

ADVERSARY_KEYS = {
    "attack": "random | mas | las | learned",
    "adversary": "learned: the adversary folder/zip, or an in-memory SB3 PPO model (alternation)",
    "budget": "B for LAS, per-step b for random/MAS (b = budget / horizon if per_step_from_window)",
    "horizon": "LAS window H (default 5)",
    "spatial": "l1 | l2 | linf (default l2)",
    "temporal": "l1 | l2 (default l2)",
    "prob": "fraction of episodes attacked (default 1.0)",
    "warmup_steps": "no attack before this many steps (default 0)",
    "curriculum_steps": "budget ramps linearly from curriculum_start x budget to the full budget (default 0: off)",
    "curriculum_start": "initial budget fraction of the curriculum (default 0.25)",
    "per_step_from_window": "random/MAS: budget is B and b = B / horizon (default true when horizon is given)",
    "steps": "gradient steps K", "step_size": "gradient step size",
    "hold": "random: one constant δ per episode instead of a fresh one per step (default false)",
    "radius": "random with hold: full (||δ|| = b) or uniform (||δ|| = U(0, 1) b per episode; default full)",
    "eval_attacks": "attacks for RobustEvalCallback (list of {attack, budget, horizon, ...}; default: this one)",
    "eval_freq": "RobustEvalCallback period in steps (default 50000)",
    "eval_episodes": "episodes per robust evaluation (default 5)",
    "best_metric": "robust metric that picks best_model.zip: worst | mean | <attack name> (default worst)",
    "atla": "learned without an adversary: alternating training options (robust_rl.train.alternating)",
}


def build_attack(cfg: dict[str, Any], *, seed: int = 0) -> Attack:
    """An Attack from an adversary/eval config mapping (validated: unknown keys name themselves)."""
    unknown = set(cfg) - set(ADVERSARY_KEYS) - {"name"}
    if unknown:
        raise ValueError(f"adversary: unknown keys {sorted(unknown)}; allowed: {', '.join(sorted(ADVERSARY_KEYS))}")
    name = str(cfg.get("attack", "las")).lower()
    if name == "none":
        raise ValueError("adversary: attack 'none' puts no adversary in the loop; drop --adversary instead")
    if "budget" not in cfg:
        raise ValueError(f"adversary: '{name}' needs a budget (--adv-budget B)")
    opts = {k: cfg[k] for k in ("steps", "step_size", "adversary") if k in cfg}
    for key in ("hold", "radius"):
        if key in cfg:
            if name != "random":
                raise ValueError(f"adversary: {key!r} is an option of attack 'random', not {name!r}; remove it")
            opts[key] = cfg[key]
    horizon = cfg.get("horizon")
    if name not in ("las", "learned") and not cfg.get("per_step_from_window", horizon is not None):
        horizon = None
    return make_attack(name, budget=float(cfg["budget"]), horizon=None if horizon is None else int(horizon),
                       spatial=cfg.get("spatial", "l2"), temporal=cfg.get("temporal", "l2"), seed=seed, **opts)


class AdversarialActionVecEnv(VecEnvWrapper):
    """Perturbs the actions of attacked episodes with ``attack`` against the learner's current policy.

    ``victim`` is attached by ``AdversarialTrainingCallback`` at training start (a live adapter over the
    learner's policy that normalises observations with the training VecNormalize's current statistics).
    """

    def __init__(self, venv, attack: Attack, *, prob: float = 1.0, seed: int = 0):
        super().__init__(venv)
        if not 0.0 <= float(prob) <= 1.0:
            raise ValueError(f"adversary prob must be in [0, 1], got {prob}")
        self.attack = attack
        self.base_budget = attack.budget
        self.prob = float(prob)
        self.enabled = True
        self.victim = None
        self.rng = np.random.default_rng(seed)
        self.attacked = np.zeros(self.num_envs, dtype=bool)
        self._obs: np.ndarray | None = None
        self._stats: list[dict] = []
        self._sims = None
        space = self.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        attack.reset(self.num_envs, space)

    # -- schedule ---------------------------------------------------------------------------------------------
    def set_budget_scale(self, scale: float) -> None:
        self.attack.budget = self.base_budget * float(scale)

    def redraw(self) -> None:
        """Draw again which of the running episodes are attacked (after ``prob`` changed at training start)."""
        self.attacked[:] = self.rng.random(self.num_envs) < self.prob

    def _draw(self, rows: np.ndarray) -> None:
        self.attacked[rows] = self.rng.random(len(rows)) < self.prob
        self.attack.episode_start(rows)

    # -- VecEnv API ---------------------------------------------------------------------------------------------
    def reset(self):
        obs = self.venv.reset()
        self._obs = np.array(obs, copy=True)
        self._draw(np.arange(self.num_envs))
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        delta = np.zeros_like(actions)
        rows = np.nonzero(self.attacked)[0] if self.enabled and self.victim is not None else np.zeros(0, int)
        if rows.size and self.attack.budget > 0:
            if self.attack.needs_simulators and self._sims is None:
                from robust_rl.envs.virtual import sims_for

                self._sims = sims_for(self.venv)
            delta[rows] = self.attack.perturb(self.victim, self._obs[rows], actions[rows], rows=rows,
                                              sims=self._sims)
        executed = apply(actions, delta, self.low, self.high)
        self._step_stats = (delta, executed - actions, rows)
        self.venv.step_async(executed.astype(self.action_space.dtype))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        delta, executed_delta, rows = self._step_stats
        attacked = np.zeros(self.num_envs, dtype=bool)
        attacked[rows] = True
        l2 = np.linalg.norm(delta, axis=-1)
        for i, info in enumerate(infos):
            info["adv"] = {"attacked": bool(attacked[i]), "delta_l2": float(l2[i]),
                           "delta_l1": float(np.abs(delta[i]).sum()),
                           "clip_loss": float(np.linalg.norm(delta[i] - executed_delta[i])),
                           "budget": float(self.attack.budget)}
        self._obs = np.array(obs, copy=True)
        done_rows = np.nonzero(dones)[0]
        if done_rows.size:
            self._draw(done_rows)
        return obs, rewards, dones, infos


class MirrorVecEnv(VecEnvWrapper):
    """A do-nothing layer that gives an eval env the same wrapper depth as an adversarial training env (SB3's
    ``sync_envs_normalization`` walks both chains in lockstep)."""

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


def find_adversary(env) -> AdversarialActionVecEnv | None:
    layer = env
    while layer is not None:
        if isinstance(layer, AdversarialActionVecEnv):
            return layer
        layer = getattr(layer, "venv", None)
    return None
