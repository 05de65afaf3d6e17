"""``train_fault_adversary``: PPO learns *when* a fault strikes, against a frozen victim; writes the trigger's folder.

The learned attack of the faults kind (``robust_rl.attacks.fault_learned.TriggeredFault``): the fault, its severity
and its actuators are fixed (by default the actuators of the universal fault of that severity,
``robust_rl.eval.kind_search.search_faults`` over ``onsets``, fitted on training seeds), and a policy chooses the
onset from the state. Its MDP is ``FaultOnsetEnv``: the adversary observes ``fault_observation(s_t, clip(π(s_t)),
t)`` and acts with u ∈ [−1, 1]; the fault starts at the first step with u > 0 and runs to the episode's end (the
executed actions are ``TriggeredFault``'s, the evaluator's own); reward: minus the victim's.

Exploration: the actor starts with zero output weights and output bias ``start_bias`` (default −1.4; with
log σ = −0.5 a sampled u exceeds 0 on about 1% of steps, so the onsets tried spread over the episode, while the
deterministic start never fires). With ``fallback`` (default, when the actuators come from the universal search)
the fault strikes at the universal fault's onset at the latest, so the start is the universal fault itself and
the trigger learns where an earlier, state-chosen onset hurts more. Selection plays each checkpoint's
deterministic trigger on ``select_episodes`` training episodes and keeps the one with the lowest victim return
(ties: the later checkpoint). PPO settings, policy, seeds and the folder's layout are the ā trainer's
(``robust_rl.train.takeover_adversary``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from robust_rl.attacks.fault_learned import (
    CARD_KIND,
    OBS_FEATURES,
    TriggeredFault,
    fault_observation,
    load_fault_trigger,
)
from robust_rl.attacks.faults import FAULTS
from robust_rl.errors import UserError
from robust_rl.train.adversary import save_adversary
from robust_rl.train.adversary_env import TRAIN_SEED_BASE, training_seeds
from robust_rl.train.takeover_adversary import (
    TAKEOVER_POLICY,
    TAKEOVER_PPO,
    check_counts,
    learn_with_checkpoints,
    publish_chosen,
    resolve_victim,
)
from robust_rl.train.takeover_env import FrozenVictimEnv

__all__ = ["FaultOnsetEnv", "train_fault_adversary"]


class FaultOnsetEnv(FrozenVictimEnv):
    """The trigger's MDP (module doc): the victim's env, the frozen victim, one fault of fixed severity and
    actuators. Episode seeds as ``TakeoverEnv``'s; ``reset(options={"episode_seed": s})`` forces one."""

    def __init__(self, env, victim, *, fault: str, budget: float, actuators, noop=None, latest: int | None = None,
                 seed: int = 0, deterministic_victim: bool = True, env_kwargs=None):
        self._bind(env, victim, deterministic_victim=deterministic_victim, env_kwargs=env_kwargs)
        self._u = np.zeros(1)
        self.attack = TriggeredFault.from_budget(fault=fault, budget=budget, actuators=actuators, noop=noop, seed=0)
        self.attack.latest = latest
        self.attack.trigger = lambda obs, actions, t: self._u
        n = int(np.prod(self.env.observation_space.shape)) + self.action_dim + 1
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._seeds = np.random.default_rng([int(seed), 0xFA17])

    def _observe(self) -> np.ndarray:
        return fault_observation(self._obs[None], np.clip(self._nominal, self.low, self.high), self._t)[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seeds = np.random.default_rng([int(seed), 0xFA17])
        options = options or {}
        episode_seed = int(options["episode_seed"]) if "episode_seed" in options else \
            TRAIN_SEED_BASE + int(self._seeds.integers(0, 2**31))
        self.attack.reset(1, self.env.action_space)
        obs, info = self.env.reset(seed=episode_seed)
        self._obs, self._episode_seed, self._t = np.asarray(obs), episode_seed, 0
        self._act()
        return self._observe(), {**info, "episode_seed": episode_seed}

    def step(self, action):
        self._u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0).reshape(1)
        reward, terminated, truncated, info, executed = self._real_step()
        info = {**info, "victim_reward": reward, "onset": int(self.attack.onsets[0]), "executed": executed}
        return self._observe(), -reward, terminated, truncated, info


def train_fault_adversary(victim, env_id: str, *, fault: str, budget: float, out, actuators=None,
                          onsets=(0, 50, 150, 300), noop=None, timesteps: int = 60_000, seed: int = 0,
                          n_envs: int = 4, checkpoints: int = 4, select_episodes: int = 2, start_bias: float = -1.4,
                          ppo_kwargs: dict | None = None, policy_kwargs: dict | None = None,
                          victim_sha256: str | None = None, victim_name: str | None = None, fallback: bool = True,
                          progress: bool = False) -> Path:
    """Train a trigger for ``fault`` at severity ``budget`` against ``victim`` on ``env_id``; returns ``out``
    (module doc). ``actuators`` None: the universal fault's, searched over ``onsets`` on training seeds, and with
    ``fallback`` the fault strikes at the universal onset at the latest (``TriggeredFault.latest``)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    if fault not in FAULTS:
        raise UserError(f"unknown fault {fault!r}; use one of {', '.join(FAULTS)}")
    check_counts(timesteps=timesteps, n_envs=n_envs, checkpoints=checkpoints, select_episodes=select_episodes)
    victim, victim_name, victim_sha256 = resolve_victim(victim, victim_name, victim_sha256)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    torch.set_num_threads(1)
    search, latest = None, None
    if actuators is None:  # the universal fault's actuators, fitted on training seeds (never evaluation seeds)
        from robust_rl.eval.kind_search import search_faults

        fit_seed = int(training_seeds(seed * 1000 + 996, 1)[0])
        best = search_faults(victim, env_id, fault=fault, budget=budget, onsets=list(onsets), noop=noop,
                             fit_seed=fit_seed, eval_seed=0)
        actuators = [int(i) for i in np.atleast_1d(best.actuators_arg)]
        search = {"actuators": actuators, "onset": int(best.onset), "fit_seed": fit_seed,
                  "best_fit_return": best.fit.get("best_fit_return")}
        latest = int(best.onset) if fallback else None
    actuators = [int(i) for i in np.atleast_1d(actuators)]

    def factory(i):
        return lambda: FaultOnsetEnv(env_id, victim, fault=fault, budget=budget, actuators=actuators, noop=noop,
                                     latest=latest, seed=seed * 1000 + i)

    hp = {**TAKEOVER_PPO, **(ppo_kwargs or {})}
    pol = {**TAKEOVER_POLICY, **(policy_kwargs or {})}
    venv = VecNormalize(VecMonitor(DummyVecEnv([factory(i) for i in range(n_envs)])), norm_obs=True,
                        norm_reward=True, gamma=float(hp["gamma"]))
    act_fn = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pol["activation"]]
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": list(pol["net_arch"]), "activation_fn": act_fn,
                               "log_std_init": float(pol["log_std_init"])}, **hp)
    venv.seed(seed * 1000)
    with torch.no_grad():  # the start never fires deterministically; sampled u fire on a few steps (module doc)
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.fill_(float(start_bias))
    probe = venv.venv.venv.envs[0]
    card: dict[str, Any] = {
        "kind": CARD_KIND, "version": 1, "env_id": env_id,
        "victim": {"name": victim_name or getattr(victim, "name", "victim"), "algo": getattr(victim, "algo", None),
                   "sha256": victim_sha256},
        "fault": {"fault": fault, "budget": budget, "actuators": actuators, "noop": noop, "universal": search,
                  "latest": latest,
                  "fires": "at the first step where the trigger's output u > 0, or at step latest if it has not "
                           "fired by then; the fault runs to the episode's end"},
        "observation": {"features": list(OBS_FEATURES), "dim": int(probe.observation_space.shape[0]),
                        "normalised_by": "VecNormalize of its own training (obs_norm.npz)"},
        "reward": "minus the env reward (no shaping)",
        "policy": {"algo": "ppo", **{k: pol[k] for k in ("net_arch", "activation", "log_std_init")},
                   "start_bias": float(start_bias)},
        "training": {"timesteps": int(timesteps), "seed": int(seed), "n_envs": int(n_envs), "ppo": hp,
                     "episode_seeds": "training_seeds-style draws in [2^31, 2^32), disjoint from evaluation seeds",
                     "torch_threads": 1},
        "curve": [], "checkpoints": [],
    }
    save_adversary(model, venv, out / "checkpoints" / "step_0",
                   {**card, "training": {**card["training"], "timesteps": 0}, "checkpoint_of": ".."})
    card["checkpoints"].append({"timesteps": 0, "path": "checkpoints/step_0"})
    learn_with_checkpoints(model, venv, out, card, timesteps=int(timesteps), checkpoints=int(checkpoints),
                           started=(t_wall, t_cpu), progress=progress)
    venv.close()
    card["selection"] = _select(victim, env_id, out, card, episodes=int(select_episodes), seed=int(seed))
    return publish_chosen(out, card)


def _select(victim, env_id: str, out: Path, card: dict[str, Any], *, episodes: int, seed: int) -> dict[str, Any]:
    """The checkpoint whose deterministic trigger gives the victim the lowest mean return on ``episodes`` training
    episodes (stream seed·1000 + 998); ties go to the later checkpoint."""
    f = card["fault"]
    seeds = training_seeds(seed * 1000 + 998, episodes)
    scores = {}
    for ck in card["checkpoints"]:
        trigger = load_fault_trigger(out / ck["path"])
        env = FaultOnsetEnv(env_id, victim, fault=f["fault"], budget=f["budget"], actuators=f["actuators"],
                            noop=f["noop"], latest=f.get("latest"))
        total = 0.0
        try:
            for s in seeds:
                x, _ = env.reset(options={"episode_seed": int(s)})
                done = False
                while not done:
                    x, r, term, trunc, _ = env.step(np.clip(trigger.forward(x[None])[0], -1.0, 1.0))
                    total -= r
                    done = term or trunc
        finally:
            env.close()
        scores[ck["path"]] = round(total / len(seeds), 3)
    best = min(scores.values())
    return {"chosen": [p for p, v in scores.items() if v == best][-1], "victim_return_on_training_seeds": scores,
            "episodes": int(episodes), "seed_stream": seed * 1000 + 998, "deterministic_policy": True}
