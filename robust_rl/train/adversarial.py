"""The in-loop adversary: a ``VecEnvWrapper`` that perturbs the learner's actions before the envs see them.

SB3 calls ``env.step(actions)`` from inside ``learn()``; this wrapper sits directly on the raw envs (below
VecNormalize, so attacks see raw observations, like the evaluator) and replaces each attacked env's action
a by clip(a + δ, low, high). The learner's buffer keeps its own action a (its log-probability stays
correct); only the environment sees the perturbed one. Which episodes are attacked is drawn per episode
with probability ``prob`` (Tessler et al.'s probabilistic-robust MDP); the budget can be scaled by a
schedule. LAS looks ahead on exact copies of each sub-env (DummyVecEnv directly, SubprocVecEnv through
``env_method``), so training envs must come from ``robust_rl.envs.make_env``.

Per-step statistics go into ``info["adv"]``: attacked (bool), delta_l2, delta_l1, clip_loss, budget, and
under the PR-MDP ``took`` (this step's action was taken over).

Threats of another kind (an adversary config with ``threat: pr-mdp``/``nr-mdp``/``faults``/``coupled``,
checked by ``robust_rl.train.recipes.expand_kind``): the attack is the one the evaluator runs, built by
``robust_rl.eval.kind_search.build_kind_attack`` — ``PRMDPAttack``, ``NRMDPAttack``, ``FaultAttack``,
``CoupledAttack`` — and executed here through the same ``perturb`` and ``apply`` as ``evaluate`` and
``robust_rl.attacks.wrapper.ThreatWrapper`` (row i of this VecEnv draws the same per-row stream as the
wrapper's ``row=i``; tested). ``budget`` is the kind's grid value (α, ε, a severity); the curriculum scales
α or ε. A ``universal`` attack is fitted against the learner: ``build_attack`` returns an ``UnfittedAttack``
that ``AdversarialActionVecEnv.refit(victim)`` replaces (``AdversarialTrainingCallback`` calls it at
training start and every ``refit_freq`` steps); until then it refuses to perturb.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import Attack, apply
from robust_rl.errors import UserError
from robust_rl.spec_schema import COUNT, FLAG, NUMBER, problem
from robust_rl.train.recipes import expand_threat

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
    "threat": "a threat model (attacks/<name>.yaml); one of another kind (pr-mdp, nr-mdp, faults, coupled) "
              "puts that kind's attack in the loop (robust_rl.train.recipes)",
    "kind": "set by robust_rl.train.recipes.expand_kind: the kind of the threat",
    "env_id": "set by robust_rl.train.recipes.expand_kind: the env the kind's attack is built for",
    "fault": "faults threats: stuck | drop | delay | gain",
    "refit_freq": "universal attacks of a kind: refit against the learner every this many steps (default 0: "
                  "only at training start)",
}


_STRING = {"type": ["string", "null"]}
_NORM = {"type": ["string", "integer", "number"], "x-expect": "a norm name (l1, l2, linf)"}
_TYPES: dict[str, Any] = {
    "attack": {"type": "string"}, "adversary": {}, "budget": NUMBER, "horizon": COUNT, "spatial": _NORM,
    "temporal": _NORM, "prob": NUMBER, "warmup_steps": COUNT, "curriculum_steps": COUNT, "curriculum_start": NUMBER,
    "per_step_from_window": FLAG, "steps": COUNT, "step_size": NUMBER, "hold": FLAG, "radius": {"type": "string"},
    "eval_attacks": {"type": ["array", "null"], "items": {"type": "object"},
                     "x-expect": "a list of attack mappings ({attack, budget, horizon, ...})"},
    "eval_freq": COUNT, "eval_episodes": COUNT, "best_metric": {"type": "string"},
    "atla": {"type": ["object", "null"], "x-expect": "a mapping of options"}, "threat": _STRING, "kind": _STRING,
    "env_id": _STRING, "fault": _STRING, "refit_freq": COUNT, "name": {"type": ["string", "null"]},
}
assert set(_TYPES) == {*ADVERSARY_KEYS, "name"}
#: An adversary or evaluation-attack block (``build_attack``): its keys and their types; values are checked by the
#: attack and the callbacks that read them.
ADVERSARY_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object",
    "x-expect": "a mapping (attack, budget, ...)", "properties": _TYPES, "additionalProperties": False,
    "x-unknown": f"unknown keys are refused, not passed on to the attack; allowed: {', '.join(sorted(ADVERSARY_KEYS))}",
}


class UnfittedAttack(Attack):
    """Stands in for an attack fitted against the learner (a kind's universal ā, fault or δ) until
    ``fit_against(victim)`` builds it; ``perturb`` before that is a one-line ``UserError``."""

    name = "unfitted"

    def __init__(self, fit: Callable[[Any], Attack], *, budget: float, what: str):
        super().__init__(budget=budget)
        self._fit, self.what = fit, what

    def fit_against(self, victim) -> Attack:
        """The fitted attack against ``victim`` (a frozen copy of the learner)."""
        return self._fit(victim)

    def _perturb(self, victim, obs, actions, rows, sims):
        raise UserError(f"{self.what} is fitted against the learner and was not yet: AdversarialTrainingCallback "
                        "fits it at training start (or call AdversarialActionVecEnv.refit(victim))")

    def _cap(self, rows):
        return np.zeros(len(rows))

    def config(self) -> dict[str, Any]:
        return {**super().config(), "unfitted": self.what}


def _kind_attack(cfg: dict[str, Any], seed: int, eval_seed: int | None) -> Attack:
    """The in-loop attack of a block naming a threat of another kind (expanded by ``recipes.expand_kind``)."""
    from robust_rl.attacks.threat import load_threat
    from robust_rl.eval.kind_search import build_kind_attack

    threat = load_threat(str(cfg["threat"]))
    name, budget, env_id = str(cfg["attack"]), float(cfg["budget"]), cfg.get("env_id")
    kwargs = {"budget": budget, "env_id": env_id, "fault": cfg.get("fault"), "seed": int(seed)}
    if name == "universal":
        # fit seeds disjoint from the robust evaluation's (RobustEvalCallback: training seed + 20000)
        held_out = int(seed) + 20_000 if eval_seed is None else int(eval_seed)

        def fit(victim, _threat=threat, _kw=kwargs):
            return build_kind_attack(_threat, "universal", victim=victim, eval_seed=held_out, **_kw)

        return UnfittedAttack(fit, budget=budget, what=f"{threat.kind} universal ({threat.name}, budget {budget:g})")
    return build_kind_attack(threat, name, adversary=cfg.get("adversary"), **kwargs)


def build_attack(cfg: dict[str, Any], *, seed: int = 0, eval_seed: int | None = None) -> Attack:
    """An Attack from an adversary/eval config mapping (keys and types checked by ``ADVERSARY_SCHEMA``).

    A ``threat:`` key is expanded first (``robust_rl.train.recipes.expand_threat``, with the block's
    ``env_id``); a threat of another kind gives that kind's attack (module doc). ``eval_seed``: the seed of
    the evaluation a fitted (universal) kind attack must not fit on (default ``seed`` + 20000, the robust
    evaluation's seed in training)."""
    bad = problem(cfg, ADVERSARY_SCHEMA)
    if bad is not None:
        raise UserError(f"adversary: {bad}")
    if cfg.get("threat") is not None and not cfg.get("kind"):
        cfg = expand_threat(cfg, env_id=cfg.get("env_id"))
    if cfg.get("kind"):
        return _kind_attack(cfg, seed, eval_seed)
    for key in ("env_id", "fault", "refit_freq"):
        if key in cfg:
            raise UserError(f"adversary: {key!r} applies to threats of another kind (pr-mdp, nr-mdp, faults, "
                             "coupled) only; remove it")
    name = str(cfg.get("attack", "las")).lower()
    if name == "none":
        raise UserError("adversary: attack 'none' puts no adversary in the loop; drop --adversary instead")
    if "budget" not in cfg:
        raise UserError(f"adversary: '{name}' needs a budget (--adv-budget B)")
    opts = {k: cfg[k] for k in ("steps", "step_size", "adversary") if k in cfg}
    for key in ("hold", "radius"):
        if key in cfg:
            if name != "random":
                raise UserError(f"adversary: {key!r} is an option of attack 'random', not {name!r}; remove it")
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
            raise UserError(f"adversary prob must be in [0, 1], got {prob}")
        self.attack = attack
        self.fitter = attack if isinstance(attack, UnfittedAttack) else None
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

    def refit(self, victim) -> Attack:
        """Fit the attack again against ``victim`` (an ``UnfittedAttack``'s fit: a kind's universal) and put it
        in the loop at the current budget scale. Running episodes go on under the new attack as if they had
        just started (its per-row state and episode step restart)."""
        if self.fitter is None:
            raise ValueError(f"the in-loop attack {self.attack.name!r} is not fitted against the learner")
        scale = self.attack.budget / self.base_budget if self.base_budget else 1.0
        attack = self.fitter.fit_against(victim)
        attack.reset(self.num_envs, self.action_space)
        self.attack, self.base_budget = attack, attack.budget
        self.set_budget_scale(scale)
        return attack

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
        took = None
        if rows.size and self.attack.budget > 0:
            if self.attack.needs_simulators and self._sims is None:
                from robust_rl.envs.virtual import sims_for

                self._sims = sims_for(self.venv)
            delta[rows] = self.attack.perturb(self.victim, self._obs[rows], actions[rows], rows=rows,
                                              sims=self._sims)
            if getattr(self.attack, "took", None) is not None:  # PR-MDP: the rows taken over at this step
                took = np.zeros(self.num_envs, dtype=bool)
                took[rows] = self.attack.took[rows]
        executed = apply(actions, delta, self.low, self.high)
        self._step_stats = (delta, executed - actions, rows, took)
        self.venv.step_async(executed.astype(self.action_space.dtype))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        delta, executed_delta, rows, took = self._step_stats
        attacked = np.zeros(self.num_envs, dtype=bool)
        attacked[rows] = True
        l2 = np.linalg.norm(delta, axis=-1)
        for i, info in enumerate(infos):
            info["adv"] = {"attacked": bool(attacked[i]), "delta_l2": float(l2[i]),
                           "delta_l1": float(np.abs(delta[i]).sum()),
                           "clip_loss": float(np.linalg.norm(delta[i] - executed_delta[i])),
                           "budget": float(self.attack.budget)}
            if getattr(self.attack, "took", None) is not None:
                info["adv"]["took"] = bool(took is not None and took[i])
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
