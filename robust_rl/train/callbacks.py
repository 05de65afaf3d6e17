"""SB3 callbacks for adversarial training: steer and watch the in-loop adversary, evaluate robustness.

TensorBoard keys (documented in the README):
  adv/enabled, adv/attack_prob, adv/budget, adv/attacked_step_frac, adv/delta_l2_mean, adv/delta_l1_mean,
  adv/clip_loss_mean, adv/attacked_ep_rew_mean, adv/clean_ep_rew_mean,
  adv/takeover_frac (PR-MDP: taken-over steps per attacked step), adv/refit_return (a fitted kind attack's
  fit return at its last refit), adv/refits
  robust/nominal/mean_reward, robust/<attack>/mean_reward, robust/<attack>/degradation,
  robust/<attack>/spent_l2, robust/best_metric
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from robust_rl.agents.victims import CriticVictim, GaussianPolicyVictim, NAFVictim, ObsNormalizer, Victim
from robust_rl.errors import UserError
from robust_rl.io import atomic_path
from robust_rl.train.adversarial import UnfittedAttack, build_attack, find_adversary


class LiveNormalizer:
    """Normalises with a training VecNormalize's *current* running statistics."""

    def __init__(self, vecnormalize):
        self.vn = vecnormalize

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.vn.normalize_obs(np.asarray(obs)).astype(np.float32)


def live_victim(model, *, frozen: bool = False) -> Victim:
    """A victim over ``model``'s current policy. ``frozen=True`` copies the normalisation statistics
    (for evaluations that must not drift while they run)."""
    from stable_baselines3 import A2C, PPO

    from robust_rl.algos.naf import NAF

    vn = model.get_vec_normalize_env()
    normalizer = None
    if vn is not None and vn.norm_obs:
        normalizer = ObsNormalizer.from_vecnormalize(vn) if frozen else LiveNormalizer(vn)
    if isinstance(model, (PPO, A2C)):
        cls, algo = GaussianPolicyVictim, "ppo"
    elif isinstance(model, NAF):
        cls, algo = NAFVictim, "ddqn"
    else:
        cls, algo = CriticVictim, type(model).__name__.lower()
    kwargs = {"fast": frozen} if cls is GaussianPolicyVictim else {}  # numpy weights are a copy: frozen only
    return cls(model, algo=algo, normalizer=normalizer, name="learner", **kwargs)


class AdversarialTrainingCallback(BaseCallback):
    """Attaches the learner to the ``AdversarialActionVecEnv``, schedules it, logs ``adv/*``.

    prob: fraction of episodes attacked. warmup_steps: no attack before. curriculum_steps: the budget ramps
    linearly from ``curriculum_start`` × budget to the full budget over this many steps after warm-up.
    An attack fitted against the learner (``AdversarialActionVecEnv.fitter``: a kind's universal) is fitted
    at training start against a frozen copy of the learner and again at the first rollout end after every
    ``refit_freq`` steps (0: never again).
    """

    def __init__(self, *, prob: float = 1.0, warmup_steps: int = 0, curriculum_steps: int = 0,
                 curriculum_start: float = 0.25, hparams: dict[str, Any] | None = None, log_every: int = 2048,
                 refit_freq: int = 0, verbose: int = 0):
        super().__init__(verbose)
        if not 0.0 <= prob <= 1.0:
            raise UserError(f"prob must be in [0, 1], got {prob}")
        if warmup_steps < 0 or curriculum_steps < 0:
            raise UserError("warmup_steps and curriculum_steps must be >= 0")
        if isinstance(refit_freq, bool) or not isinstance(refit_freq, (int, np.integer)) or refit_freq < 0:
            raise UserError(f"refit_freq must be an integer >= 0 (steps; 0: fit once), got {refit_freq!r}")
        self.refit_freq, self.refits, self._last_refit = int(refit_freq), 0, 0
        self.prob, self.warmup_steps, self.curriculum_steps = prob, warmup_steps, curriculum_steps
        self.curriculum_start = curriculum_start
        self.hparams = dict(hparams or {})
        self.log_every = log_every
        self.adversary = None

    def _on_training_start(self) -> None:
        from stable_baselines3.common.logger import HParam


        self.adversary = find_adversary(self.model.get_env())
        if self.adversary is None:
            raise ValueError("AdversarialTrainingCallback: the training env has no AdversarialActionVecEnv; "
                             "wrap it with robust_rl.train.wrap_adversary(venv, cfg)")
        self.adversary.victim = live_victim(self.model)
        if self.adversary.fitter is not None:
            self._refit()
        n = self.adversary.num_envs
        self._ep_attacked = np.zeros(n, dtype=bool)
        self._attacked_returns: deque = deque(maxlen=100)
        self._clean_returns: deque = deque(maxlen=100)
        self._reset_window()
        self._last_record = self.num_timesteps
        hp = {"algo": type(self.model).__name__, **self.hparams,
              "adv/prob": self.prob, "adv/warmup_steps": self.warmup_steps,
              "adv/curriculum_steps": self.curriculum_steps}
        self.logger.record("hparams", HParam(hp, {"rollout/ep_rew_mean": 0.0, "robust/best_metric": 0.0}),
                           exclude=("stdout", "log", "json", "csv"))
        self._apply_schedule()
        self.adversary.redraw()  # the env was reset (and drawn) before this callback set prob

    def _refit(self) -> None:
        attack = self.adversary.refit(live_victim(self.model, frozen=True))
        self.refits += 1
        self._last_refit = self.num_timesteps
        fit = getattr(attack, "fit", None) or {}
        if "best_fit_return" in fit:
            self.logger.record("adv/refit_return", float(fit["best_fit_return"]))
        self.logger.record("adv/refits", float(self.refits))

    def _reset_window(self) -> None:
        self._steps = self._attacked_steps = self._took = 0
        self._l2 = self._l1 = self._clip = 0.0

    def budget_scale(self, t: int) -> float:
        if self.curriculum_steps == 0:
            return 1.0
        frac = max(0.0, min(1.0, (t - self.warmup_steps) / self.curriculum_steps))
        return self.curriculum_start + (1.0 - self.curriculum_start) * frac

    def _apply_schedule(self) -> None:
        t = self.num_timesteps
        self.adversary.enabled = t >= self.warmup_steps
        self.adversary.prob = self.prob
        self.adversary.set_budget_scale(self.budget_scale(t))

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for i, info in enumerate(infos):
            adv = info.get("adv")
            if adv is None:
                continue
            self._steps += 1
            if adv["attacked"]:
                self._ep_attacked[i] = True
                self._attacked_steps += 1
                self._l2 += adv["delta_l2"]
                self._l1 += adv["delta_l1"]
                self._clip += adv["clip_loss"]
                self._took += bool(adv.get("took", False))
            if dones[i]:
                if "episode" in info:
                    target = self._attacked_returns if self._ep_attacked[i] else self._clean_returns
                    target.append(float(info["episode"]["r"]))
                self._ep_attacked[i] = False
        self._apply_schedule()
        if self.num_timesteps - self._last_record >= self.log_every:
            self._record()
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps - self._last_record >= self.log_every or not hasattr(self.model, "replay_buffer"):
            self._record()
        if self.adversary.fitter is not None and self.refit_freq and \
                self.num_timesteps - self._last_refit >= self.refit_freq:
            self._refit()

    def _record(self) -> None:
        if self._steps == 0:
            return
        rec = self.logger.record
        rec("adv/enabled", float(self.adversary.enabled))
        rec("adv/attack_prob", self.prob)
        rec("adv/budget", float(self.adversary.attack.budget))
        rec("adv/attacked_step_frac", self._attacked_steps / self._steps)
        k = max(self._attacked_steps, 1)
        rec("adv/delta_l2_mean", self._l2 / k)
        rec("adv/delta_l1_mean", self._l1 / k)
        rec("adv/clip_loss_mean", self._clip / k)
        if getattr(self.adversary.attack, "took", None) is not None:
            rec("adv/takeover_frac", self._took / k)
        if self._attacked_returns:
            rec("adv/attacked_ep_rew_mean", float(np.mean(self._attacked_returns)))
        if self._clean_returns:
            rec("adv/clean_ep_rew_mean", float(np.mean(self._clean_returns)))
        self._last_record = self.num_timesteps
        self._reset_window()


class RobustEvalCallback(BaseCallback):
    """Every ``eval_freq`` steps: evaluate the current policy nominally and under each attack on fixed seeds,
    log ``robust/*``, and keep ``best_model.zip`` by ``best_metric`` ("worst": the lowest attacked mean
    return; "mean": the mean over attacks; or an attack's name)."""

    def __init__(self, env_id: str, attacks: list[dict[str, Any]], *, eval_freq: int = 50_000, episodes: int = 5,
                 seed: int = 0, best_metric: str = "worst", save_dir: str | Path | None = None,
                 deterministic: bool = True, verbose: int = 0):
        super().__init__(verbose)
        self.env_id, self.attack_specs = env_id, list(attacks)
        for spec in self.attack_specs:  # fail at construction, not after hours of training
            build_attack({k: v for k, v in spec.items() if k != "name"}, seed=seed)
        self.names = [str(s.get("name") or s.get("attack", "las")) for s in self.attack_specs]
        if best_metric not in ("worst", "mean", *self.names):
            raise UserError(f"best_metric {best_metric!r}: use worst, mean or one of {self.names}")
        self.eval_freq, self.episodes, self.seed = int(eval_freq), int(episodes), int(seed)
        self.best_metric, self.save_dir, self.deterministic = best_metric, save_dir, deterministic
        self.best = -np.inf
        self.history: list[dict[str, float]] = []
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate_now()
        return True

    def evaluate_now(self) -> dict[str, float]:
        from robust_rl.eval import evaluate
        victim = live_victim(self.model, frozen=True)
        nominal = evaluate(victim, self.env_id, None, episodes=self.episodes, seed=self.seed,
                           deterministic=self.deterministic).mean_return
        row = {"timesteps": float(self.num_timesteps), "nominal": nominal}
        self.logger.record("robust/nominal/mean_reward", nominal)
        for name, spec in zip(self.names, self.attack_specs):
            attack = build_attack({k: v for k, v in spec.items() if k != "name"}, seed=self.seed,
                                  eval_seed=self.seed)
            if isinstance(attack, UnfittedAttack):  # a kind's universal: fitted against this policy
                attack = attack.fit_against(victim)
            res = evaluate(victim, self.env_id, attack, episodes=self.episodes, seed=self.seed,
                           deterministic=self.deterministic)
            row[name] = res.mean_return
            self.logger.record(f"robust/{name}/mean_reward", res.mean_return)
            self.logger.record(f"robust/{name}/degradation", res.mean_return - nominal)
            self.logger.record(f"robust/{name}/spent_l2", float(np.mean([r["spent_l2"] for r in res.records])))
        attacked = [row[n] for n in self.names]
        metric = min(attacked) if self.best_metric == "worst" else float(np.mean(attacked)) \
            if self.best_metric == "mean" else row[self.best_metric]
        self.logger.record("robust/metric", metric)
        if metric > self.best:
            self.best = metric
            if self.save_dir is not None:
                self._save_best()
        self.logger.record("robust/best_metric", self.best)
        self.history.append(row)
        self.logger.dump(self.num_timesteps)
        return row

    def _save_best(self) -> None:
        out = Path(self.save_dir)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(out / "best_model.zip") as tmp:
            self.model.save(tmp)
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            with atomic_path(out / "best_vecnormalize.pkl") as tmp:
                vn.save(str(tmp))
