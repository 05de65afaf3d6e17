"""Alternating training with learned adversaries (ATLA-style, in action space).

The agent trains through ``AdversarialActionVecEnv`` holding a ``PopulationAttack`` (one member per episode):

- ``learned``: the current δ-adversary, an SB3 PPO on ``AdversaryEnv`` (read live, in memory);
- ``snapshots``: the last ``snapshots`` adversaries of earlier phases (files, ``LearnedAttack``), sharing one
  weight equally;
- ``universal``: a universal perturbation refitted against the current agent every phase (short CEM fit);
- ``las``, ``random`` (per-step cap b = B / H^{1/p_t}) and ``bias`` (one constant δ per episode, norm ≤ b:
  ``RandomAttack(hold=True)``; weight 0 unless a recipe asks for it).

Alternation: every ``agent_rollouts`` (N) rollouts of the agent, the agent pauses (at the rollout's end, before
its gradient update) and the adversary runs ``adversary_iterations`` (M) PPO iterations on ``AdversaryEnv``
copies built around a **frozen copy** of the agent's current policy and observation statistics. Phase 0 runs
at training start, against the initial agent. The adversary is budget-conditioned over ``adversary_budgets``
points from ``budget_start × B`` to B, so it serves every budget of the ramp.

Ramp (t = total agent steps, T = the run's total, r = min(1, t / (ramp_frac · T))):
  attack probability = prob_start + (prob − prob_start) · r;  budget = B · (budget_start + (1 − budget_start) · r).

Every phase writes ``<run>/atla/phase-<k>/`` (adversary.zip, obs_norm.npz, card.json, the adversary's
VecNormalize, universal.npz, state.json written last). A resumed run (the runner's checkpoint at step S)
restores the newest phase with step ≤ S — current adversary (weights, optimiser, normalisation, step count),
snapshots (the phases before it) and the universal pattern — so adversary and agent stay matched. What a
resume restarts: the population's and the in-loop wrapper's per-episode random streams (re-seeded from seed
and S), the adversary's env episodes (fresh resets), and the adversary's episode-return window.

TensorBoard (besides AdversarialTrainingCallback's adv/*): adv/adversary_return (the adversary's mean episode
return in the last phase = minus the victim's), adv/adversary_episodes, adv/phase, adv/adversary_timesteps,
adv/pop/<member>_frac (fraction of episodes started per member since the last record), adv/pop/<member>_weight.
"""

from __future__ import annotations

import copy
import json
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from robust_rl.attacks import make_attack, step_budget
from robust_rl.attacks.learned import CARD_KIND, OBS_FEATURES
from robust_rl.attacks.projections import norm_name
from robust_rl.attacks.random_attack import RADII
from robust_rl.errors import UserError
from robust_rl.io import atomic_dir
from robust_rl.spec_schema import COUNT, NUMBER, problem
from robust_rl.train.callbacks import AdversarialTrainingCallback, RobustEvalCallback
from robust_rl.train.population import PopulationAttack

ATLA_DEFAULTS: dict[str, Any] = {
    "agent_rollouts": 2, "adversary_iterations": 2, "adversary_n_envs": 2, "adversary_n_steps": 512,
    "adversary_budgets": 3, "init_candidates": 8, "snapshots": 3, "ramp_frac": 0.5, "prob_start": 0.1,
    "budget_start": 0.25, "las": {}, "bias": {"radius": "uniform"},
    "weights": {"learned": 0.4, "snapshots": 0.2, "universal": 0.2, "las": 0.1, "random": 0.1, "bias": 0.0},
    "universal": {"population": 8, "iterations": 2, "fit_episodes": 1, "fit_max_steps": 300},
}
MEMBERS = ("learned", "snapshots", "universal", "las", "random", "bias")
#: Options of the per-phase universal fit (``fit_universal``'s keywords but those the callback sets itself).
UNIVERSAL_FIT_KEYS = ("period", "population", "iterations", "elite_frac", "fit_episodes", "fit_max_steps",
                      "deterministic", "relative", "start_step", "eval_seed", "env_kwargs", "fit_seeds")
_COUNT_OR_NULL = {"type": ["integer", "number", "null"], "x-expect": "a whole number or null"}
#: The ``atla`` options of an adversary block: their keys and types (ranges are checked by ``atla_options``).
ATLA_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "type": ["object", "null"],
    "x-expect": "a mapping of options", "additionalProperties": False,
    "properties": {
        **{k: COUNT for k in ("agent_rollouts", "adversary_iterations", "adversary_n_envs", "adversary_n_steps",
                              "adversary_budgets", "init_candidates", "snapshots")},
        **{k: NUMBER for k in ("ramp_frac", "prob_start", "budget_start")},
        "las": {"type": "object", "x-expect": "a mapping of LAS options"},
        "bias": {"type": ["object", "null"], "properties": {"radius": {"enum": list(RADII)}},
                 "additionalProperties": False},
        "weights": {"type": ["object", "null"], "properties": {m: NUMBER for m in MEMBERS},
                    "additionalProperties": False, "x-unknown": f"the members are {', '.join(MEMBERS)}"},
        "universal": {"type": ["object", "null"], "additionalProperties": False, "properties": {
            **{k: {} for k in UNIVERSAL_FIT_KEYS}, "fit_max_steps": _COUNT_OR_NULL,
            **{k: COUNT for k in ("period", "population", "iterations", "fit_episodes")}, "elite_frac": NUMBER}},
    },
}
assert set(ATLA_SCHEMA["properties"]) == set(ATLA_DEFAULTS)


def is_alternating(cfg: dict[str, Any]) -> bool:
    """An adversary block asks for alternation: attack 'learned' with no trained adversary given."""
    return str(cfg.get("attack", "las")).lower() == "learned" and cfg.get("adversary") is None


def atla_options(cfg: dict[str, Any]) -> dict[str, Any]:
    """The block's ``atla`` options over ``ATLA_DEFAULTS`` (keys and types by ``ATLA_SCHEMA``, then the ranges)."""
    raw = cfg.get("atla")
    bad = problem(raw, ATLA_SCHEMA)
    if bad is not None:
        raise UserError(f"adversary.atla: {bad}")
    raw = raw or {}
    opts = {**ATLA_DEFAULTS, **raw}
    opts["weights"] = {**ATLA_DEFAULTS["weights"], **(raw.get("weights") or {})}
    opts["universal"] = {**ATLA_DEFAULTS["universal"], **(raw.get("universal") or {})}
    opts["bias"] = {**ATLA_DEFAULTS["bias"], **(raw.get("bias") or {})}
    if not 0.0 < float(opts["ramp_frac"]) <= 1.0:
        raise UserError(f"adversary.atla.ramp_frac must be in (0, 1], got {opts['ramp_frac']!r} (e.g. 0.5)")
    if not 0.0 < float(opts["budget_start"]) <= 1.0:
        raise UserError(f"adversary.atla.budget_start must be in (0, 1], got {opts['budget_start']!r}")
    for key in ("agent_rollouts", "adversary_iterations", "adversary_n_envs", "adversary_n_steps"):
        if isinstance(opts[key], bool) or not isinstance(opts[key], int) or opts[key] < 1:
            raise UserError(f"adversary.atla.{key} must be an integer >= 1, got {opts[key]!r}")
    return opts


def threat_of(cfg: dict[str, Any]) -> tuple[float, int, str, str]:
    if "budget" not in cfg:
        raise UserError("adversary: 'learned' needs a budget (--adv-budget B), the window budget B")
    return float(cfg["budget"]), int(cfg.get("horizon", 5)), norm_name(cfg.get("spatial", "l2")), \
        norm_name(cfg.get("temporal", "l2"))


def population_for(cfg: dict[str, Any], *, seed: int = 0) -> PopulationAttack:
    """The in-loop population with its fixed members (LAS, random); the callback adds learned, snapshots and
    universal members at training start."""
    opts = atla_options(cfg)
    budget, horizon, spatial, temporal = threat_of(cfg)
    pop = PopulationAttack(budget=budget, horizon=horizon, spatial_p=spatial, temporal_p=temporal, seed=seed)
    w = opts["weights"]
    if w["las"] > 0:
        pop.set_member("las", make_attack("las", budget=budget, horizon=horizon, spatial=spatial, temporal=temporal,
                                          seed=seed, **opts["las"]), weight=w["las"])
    factor = step_budget(1.0, horizon, temporal)  # the per-step cap b = factor · B = B / H^{1/p_t}, as a fraction
    if w["random"] > 0:
        pop.set_member("random", make_attack("random", budget=budget * factor, spatial=spatial, seed=seed),
                       weight=w["random"], factor=factor)
    if w["bias"] > 0:
        pop.set_member("bias", make_attack("random", budget=budget * factor, spatial=spatial, seed=seed + 1,
                                           hold=True, radius=opts["bias"]["radius"]),
                       weight=w["bias"], factor=factor)
    return pop


def frozen_victim(model, *, prev_action: bool = False):
    """A victim over a deep copy of ``model``'s policy and a copy of its observation statistics (PPO/A2C).
    ``prev_action``: the agent sees the last executed action (its envs get ``PrevActionEnv``)."""
    from robust_rl.agents.victims import GaussianPolicyVictim, ObsNormalizer

    vn = model.get_vec_normalize_env()
    normalizer = ObsNormalizer.from_vecnormalize(vn) if vn is not None and vn.norm_obs else None
    shim = SimpleNamespace(policy=copy.deepcopy(model.policy), action_space=model.action_space,
                           observation_space=model.observation_space)
    victim = GaussianPolicyVictim(shim, algo="ppo", normalizer=normalizer, name="learner-frozen", fast=True)
    if prev_action:
        from robust_rl.envs.prev_action import PrevActionPipeline

        victim.obs_pipeline = PrevActionPipeline()
    return victim


class AlternatingCallback(AdversarialTrainingCallback):
    """Schedules the ramp, alternates agent and adversary, keeps the population, logs adv/*, saves phases."""

    def __init__(self, cfg: dict[str, Any], *, env_id: str, seed: int = 0, run_dir=None, verbose: int = 0):
        self.opts = atla_options(cfg)
        super().__init__(prob=float(cfg.get("prob", 1.0)), hparams={
            f"adv/atla_{k}": v for k, v in self.opts.items() if isinstance(v, (int, float, str, bool))},
            verbose=verbose)
        self.budget, self.horizon, self.spatial, self.temporal = threat_of(cfg)
        self.env_id, self.seed = env_id, int(seed)
        self.dir = Path(run_dir) / "atla" if run_dir is not None else None
        self.phase = -1
        self.snapshot_dirs: list[Path] = []
        self.phase_victim = None
        self.adv_model = self.adv_venv = None
        lo = self.budget * float(self.opts["budget_start"])
        k = int(self.opts["adversary_budgets"])
        self.adv_budgets = tuple(float(b) for b in (np.linspace(lo, self.budget, k) if k > 1 else [self.budget]))

    # -- schedule ---------------------------------------------------------------------------------------------
    def ramp(self, t: int) -> float:
        total = max(int(getattr(self.model, "_total_timesteps", 0) or self.total_override), 1)
        return min(1.0, t / (float(self.opts["ramp_frac"]) * total))

    total_override = 1

    def prob_at(self, t: int) -> float:
        p0 = float(self.opts["prob_start"])
        return p0 + (self.prob - p0) * self.ramp(t)

    def budget_scale(self, t: int) -> float:
        b0 = float(self.opts["budget_start"])
        return b0 + (1.0 - b0) * self.ramp(t)

    def _apply_schedule(self) -> None:
        t = self.num_timesteps
        self.adversary.enabled = True
        self.adversary.prob = self.prob_at(t)
        self.adversary.set_budget_scale(self.budget_scale(t))

    # -- training start: the adversary, the population, or a resumed phase ---------------------------------
    def _on_training_start(self) -> None:
        super()._on_training_start()
        self.pop: PopulationAttack = self.adversary.attack
        if not isinstance(self.pop, PopulationAttack):
            raise ValueError("AlternatingCallback needs the PopulationAttack of population_for(cfg) in the loop")
        self.rollout_size = int(self.model.n_steps * self.model.n_envs)
        from robust_rl.envs.prev_action import PrevActionEnv

        self.prev_action = bool(self.model.get_env().env_is_wrapped(PrevActionEnv)[0])
        self._build_adversary()
        state = self._latest_phase()
        if state is None:
            self.run_phase()
        else:
            self._restore(state)
        # The env reset (and drew members) before the learned/universal members existed: draw again now,
        # before any step of the run was taken.
        self.pop.episode_start(np.arange(self.pop.n_envs))

    def _build_adversary(self) -> None:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

        from robust_rl.train.adversary import POLICY_DEFAULTS, PPO_DEFAULTS, constant_search
        from robust_rl.train.adversary_env import AdversaryEnv

        victim = self.frozen()
        kw = {"budgets": self.adv_budgets, "horizon": self.horizon, "spatial": self.spatial,
              "temporal": self.temporal, "conditioned": len(self.adv_budgets) > 1}
        base = self.seed * 1000 + 500

        def factory(i):
            return lambda: AdversaryEnv(victim.make_gym_env(self.env_id), victim, seed=base + i, **kw)

        n = int(self.opts["adversary_n_envs"])
        venv = DummyVecEnv([factory(i) for i in range(n)])
        venv.seed(base)
        self.adv_venv = VecNormalize(VecMonitor(venv), norm_obs=True, norm_reward=True, gamma=PPO_DEFAULTS["gamma"])
        hp = {**PPO_DEFAULTS, "n_steps": int(self.opts["adversary_n_steps"]),
              "batch_size": min(PPO_DEFAULTS["batch_size"], int(self.opts["adversary_n_steps"]) * n)}
        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[POLICY_DEFAULTS["activation"]]
        self.adv_model = PPO("MlpPolicy", self.adv_venv, seed=self.seed, device="cpu", verbose=0, **hp,
                             policy_kwargs={"net_arch": list(POLICY_DEFAULTS["net_arch"]), "activation_fn": act,
                                            "log_std_init": float(POLICY_DEFAULTS["log_std_init"])})
        probe = venv.envs[0]
        self.card = {
            "kind": CARD_KIND, "version": 1, "env_id": self.env_id,
            "victim": {"name": "atla-learner", "algo": "ppo", "sha256": None},
            "threat": {"spatial": self.spatial, "temporal": self.temporal, "horizon": self.horizon,
                       "per_step": False, "relative": False, "budgets": list(self.adv_budgets),
                       "budget_conditioned": bool(probe.conditioned), "budget_scale": probe.budget_scale},
            "observation": {"features": list(OBS_FEATURES) + (["budget_over_scale"] if probe.conditioned else []),
                            "dim": int(probe.observation_space.shape[0]), "action_dim": probe.action_dim},
            "reward": "minus the env reward (no shaping)",
            "policy": {"algo": "ppo", "net_arch": list(POLICY_DEFAULTS["net_arch"]),
                       "activation": POLICY_DEFAULTS["activation"]},
            "training": {"kind": "atla", "ppo": hp, "seed": self.seed}}
        self.adv_model.adversary_card = self.card
        if self.opts["init_candidates"] and self._latest_phase() is None:
            init = constant_search(factory(n), d=probe.action_dim, horizon=self.horizon, spatial=self.spatial,
                                   temporal=self.temporal, budgets=self.adv_budgets[-2:], episodes=1,
                                   candidates=int(self.opts["init_candidates"]), seed=self.seed, max_steps=300)
            with torch.no_grad():
                self.adv_model.policy.action_net.weight.zero_()
                self.adv_model.policy.action_net.bias.copy_(torch.as_tensor(init["u"], dtype=torch.float32))
            self.card["training"]["init_search"] = init
        self._set_learned()

    def frozen(self):
        return frozen_victim(self.model, prev_action=self.prev_action)

    def _set_learned(self) -> None:
        w = self.opts["weights"]["learned"]
        self.pop.set_member("learned", make_attack(
            "learned", adversary=self.adv_model, budget=self.pop.budget, horizon=self.horizon, spatial=self.spatial,
            temporal=self.temporal, env_id=self.env_id, seed=self.seed), weight=w)

    # -- alternation --------------------------------------------------------------------------------------------
    def _on_rollout_end(self) -> None:
        super()._on_rollout_end()
        rollouts = self.num_timesteps // self.rollout_size
        if rollouts > 0 and rollouts % int(self.opts["agent_rollouts"]) == 0:
            self.run_phase()

    def run_phase(self) -> None:
        """M adversary PPO iterations against a frozen copy of the current agent; then snapshot, refit the
        universal perturbation, save the phase."""
        victim = self.frozen()
        self.phase_victim = victim
        for env in self.adv_venv.venv.venv.envs:
            env.victim = victim
        self.phase += 1
        steps = int(self.opts["adversary_iterations"]) * self.adv_model.n_steps * self.adv_model.n_envs
        self.adv_model.ep_info_buffer, self.adv_model.ep_success_buffer = deque(maxlen=100), deque(maxlen=100)
        self.adv_model.learn(total_timesteps=steps, reset_num_timesteps=False)
        returns = [float(e["r"]) for e in self.adv_model.ep_info_buffer]
        self.last_adversary_return = float(np.mean(returns)) if returns else None
        rec = self.logger.record
        if returns:
            rec("adv/adversary_return", self.last_adversary_return)
        rec("adv/adversary_episodes", len(returns))
        rec("adv/phase", self.phase)
        rec("adv/adversary_timesteps", int(self.adv_model.num_timesteps))
        pattern = self._refit_universal(victim)
        if self.dir is not None:
            self._save_phase(pattern)
        self._refresh_snapshots()

    def _refit_universal(self, victim):
        w = self.opts["weights"]["universal"]
        if w <= 0:
            return None
        from robust_rl.eval.universal_fit import fit_universal

        u = self.opts["universal"]
        fitted = fit_universal(victim, self.env_id, budget=self.budget, horizon=self.horizon, spatial=self.spatial,
                               temporal=self.temporal, fit_seed=self.seed * 1000 + 700 + self.phase,
                               seed=self.seed + self.phase, **u)
        self._set_universal(fitted.unit)
        return fitted.unit

    def _set_universal(self, pattern) -> None:
        self.pop.set_member("universal", make_attack(
            "universal", budget=self.pop.budget, pattern=pattern, horizon=self.horizon, spatial=self.spatial,
            temporal=self.temporal, seed=self.seed), weight=self.opts["weights"]["universal"])

    def _refresh_snapshots(self) -> None:
        keep = int(self.opts["snapshots"])
        w = float(self.opts["weights"]["snapshots"])
        older = self.snapshot_dirs[:-1]  # the newest phase is the current adversary ('learned') until it trains on
        chosen = older[-keep:] if keep > 0 and w > 0 else []
        wanted = {f"snapshot-{p.name}" for p in chosen}
        for key in [k for k in self.pop.names if k.startswith("snapshot-") and k not in wanted]:
            self.pop.set_weight(key, 0.0)
        for p in chosen:
            key = f"snapshot-{p.name}"
            if key not in self.pop.names or self.pop._members[key][1] == 0.0:
                self.pop.set_member(key, make_attack(
                    "learned", adversary=p, budget=self.pop.budget, horizon=self.horizon, spatial=self.spatial,
                    temporal=self.temporal, env_id=self.env_id, seed=self.seed), weight=w / len(chosen))
            else:
                self.pop.set_weight(key, w / len(chosen))

    # -- persistence ----------------------------------------------------------------------------------------------
    def _save_phase(self, pattern) -> None:
        from robust_rl.train.adversary import save_adversary

        final = self.dir / f"phase-{self.phase:04d}"
        card = {**self.card, "training": {**self.card["training"], "phase": self.phase,
                                          "agent_timesteps": int(self.num_timesteps),
                                          "timesteps": int(self.adv_model.num_timesteps)}}
        with atomic_dir(final, mkdir=True) as tmp:
            save_adversary(self.adv_model, self.adv_venv, tmp, card)
            self.adv_model.save(tmp / "adversary_full.zip")  # with optimiser state, to continue training
            self.adv_venv.save(str(tmp / "adv_vecnormalize.pkl"))
            if pattern is not None:
                np.savez(tmp / "universal.npz", pattern=np.asarray(pattern))
            (tmp / "state.json").write_text(json.dumps({
                "phase": self.phase, "agent_timesteps": int(self.num_timesteps),
                "adversary_timesteps": int(self.adv_model.num_timesteps),
                "adversary_return": getattr(self, "last_adversary_return", None)}))
        self.snapshot_dirs.append(final)

    def _phases(self) -> list[Path]:
        if self.dir is None or not self.dir.is_dir():
            return []
        return sorted(p for p in self.dir.glob("phase-*") if (p / "state.json").is_file())

    def _latest_phase(self) -> Path | None:
        t = int(self.model.num_timesteps)
        ok = [p for p in self._phases() if json.loads((p / "state.json").read_text())["agent_timesteps"] <= t]
        return ok[-1] if ok else None

    def _restore(self, phase_dir: Path) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        state = json.loads((phase_dir / "state.json").read_text())
        self.phase = int(state["phase"])
        inner = self.adv_venv.venv
        self.adv_venv = VecNormalize.load(str(phase_dir / "adv_vecnormalize.pkl"), inner)
        self.adv_model = PPO.load(phase_dir / "adversary_full.zip", env=self.adv_venv, device="cpu")
        self.adv_model.adversary_card = self.card
        self._set_learned()
        if (phase_dir / "universal.npz").is_file():
            with np.load(phase_dir / "universal.npz") as z:
                self._set_universal(z["pattern"])
        self.snapshot_dirs = [p for p in self._phases() if p.name <= phase_dir.name]
        self._refresh_snapshots()
        self.pop.rng = np.random.default_rng([self.seed, int(self.num_timesteps), 0xA71A])
        self.adversary.rng = np.random.default_rng([self.seed, int(self.num_timesteps), 0xA71B])

    # -- logging --------------------------------------------------------------------------------------------------
    def _record(self) -> None:
        if self._steps == 0:
            return
        super()._record()
        rec = self.logger.record
        rec("adv/attack_prob", float(self.adversary.prob))
        counts = self.pop.take_counts()
        total = max(sum(counts.values()), 1)
        for key, n in counts.items():
            rec(f"adv/pop/{key}_frac", n / total)
        for key, w in self.pop.weights().items():
            rec(f"adv/pop/{key}_weight", w)


def alternating_callbacks(cfg: dict[str, Any], *, env_id: str, seed: int, run_dir=None) -> list:
    """``AlternatingCallback`` plus a ``RobustEvalCallback`` (default: LAS at B; eval_attacks may name others)."""
    budget, horizon, spatial, temporal = threat_of(cfg)
    eval_attacks = cfg.get("eval_attacks") or [
        {"name": "las", "attack": "las", "budget": budget, "horizon": horizon, "spatial": spatial,
         "temporal": temporal}]
    return [AlternatingCallback(cfg, env_id=env_id, seed=seed, run_dir=run_dir),
            RobustEvalCallback(env_id, eval_attacks, eval_freq=int(cfg.get("eval_freq", 50_000)),
                               episodes=int(cfg.get("eval_episodes", 5)), seed=seed + 20_000,
                               best_metric=str(cfg.get("best_metric", "worst")), save_dir=run_dir)]
