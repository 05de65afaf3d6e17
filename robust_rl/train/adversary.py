"""``train_adversary``: PPO on ``AdversaryEnv`` against a frozen victim; writes ``adversary.zip`` + ``card.json``.

Defaults (chosen for ≤ 20 CPU-minutes per victim on one thread):
- 4 ``AdversaryEnv`` copies in a DummyVecEnv, VecMonitor, VecNormalize over the adversary's own input and
  reward (its statistics are saved as ``obs_norm.npz`` and applied by ``LearnedAttack``);
- PPO MlpPolicy [64, 64] tanh, n_steps 1024 per env, batch 256, 5 epochs, γ = 0.99, λ = 0.95, lr 1e-4,
  clip 0.1, no entropy bonus, log_std_init −1.9 (σ ≈ 0.15 in u units). Conservative on purpose: the policy
  starts at a strong constant δ (below), and exploration noise spends window budget (E‖u‖² = ‖u0‖² + dσ²),
  so with σ = 0.3, lr 3e-4, clip 0.2 the stochastic policy was measured getting weaker than its start
  (Hopper: victim return 582 -> 1484 over the first 20k steps, budget-conditioned over the grid);
- **initialised at constant δ's** (``init``, default "per-budget"): before PPO, a seeded search over constant
  u (random directions with ‖u‖_{p_s} = H^{-1/p_t}, i.e. constant δ = B·u that fits every window, plus ± each
  axis), scored by the victim's return over the first ``init_max_steps`` (400) steps of ``init_episodes`` (2)
  training episodes per candidate (two rounds: random, then perturbations of the best). It runs at the grid's
  two largest budgets (``init="constant"``: the actor's output bias is set to the best u and its output
  weights to zero), and with "per-budget" also at each budget of a conditioned grid, the policy then fitted to
  play each budget's own u (``robust_rl.train.distill``: its first layer reads only the budget feature). So
  PPO starts from the universal-perturbation strategy and only has to improve on it (a learned adversary can
  represent a constant δ; one that cannot beat it is undertrained). Measured against the leaderboard entries
  (20 seeds, 300k steps, training seed 1): "per-budget" beats MAS and LAS in every budget cell of the five zoo
  PPO agents, "constant" misses BipedalWalker B = 0.5 and 1 and HalfCheetah and Walker2d B = 0.1; with seed 2
  "per-budget" misses HalfCheetah B = 0.1 and 0.25 and BipedalWalker B = 0.5, cells where only plan hurts
  the agent (results/adversaries/README.md).
  The leaderboard's protocol 3 trains with "constant" (``protocol.ADVERSARY_INIT``).

Selection (``select_episodes`` per budget, default 4): the saved adversary is the best of step 0, the
checkpoints and the final policy, deterministic, on training episodes (``select_checkpoint``; the card's
``selection`` has every candidate's score), and with ``select_per_budget`` (default) also the best at each
budget of the grid, which ``LearnedAttack`` plays at that budget. Per-budget selection, measured: HalfCheetah
seed 2 from 2 to 3 of 4 cells beating MAS and LAS (B = 0.1 no longer significantly weaker than MAS), the
hardened Walker2d at B = 0.5 from 4598 to 2659 (results/adversaries/README.md).
The card's curve is PPO's *stochastic* training return over the budget mixture
(early rows are biased toward short episodes, the only ones finished by then): not the attack's strength.

Seeds: PPO ``seed``; training episodes from ``training_seeds`` streams seed·1000 + i (env i) and the init
search from stream seed·1000 + 999, selection from seed·1000 + 998, all in [2^31, 2^32) — disjoint from
evaluation seeds by construction.

Card (``card.json``): kind, env_id, victim (name, algo, sha256), threat (spatial, temporal, horizon,
per_step, relative, budgets, budget_conditioned, budget_scale, map), observation layout, policy, training
(timesteps, seeds, hyperparameters, init search result, wall_s, cpu_s), the training curve (one row per PPO
rollout: timesteps, victim_return_mean and ep_len_mean over the last 100 training episodes) with its
TensorBoard keys, checkpoints (sub-folders usable as adversaries), and the command line.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks import make_attack
from robust_rl.attacks.learned import CARD_KIND, OBS_FEATURES
from robust_rl.attacks.projections import norm_name
from robust_rl.errors import UserError
from robust_rl.io import atomic_path, atomic_write, sha256_file
from robust_rl.train.adversary_env import AdversaryEnv, training_seeds
from robust_rl.train.distill import constant_search

INIT_MODES = ("constant", "per-budget", "plan")
PPO_DEFAULTS: dict[str, Any] = {"n_steps": 1024, "batch_size": 256, "n_epochs": 5, "gamma": 0.99,
                                "gae_lambda": 0.95, "learning_rate": 1e-4, "clip_range": 0.1, "ent_coef": 0.0,
                                "vf_coef": 0.5, "max_grad_norm": 0.5}
POLICY_DEFAULTS: dict[str, Any] = {"net_arch": [64, 64], "activation": "tanh", "log_std_init": -1.9}
TENSORBOARD_KEYS = {
    "rollout/ep_rew_mean": "adversary's mean episode return over the last 100 training episodes = minus the "
                           "victim's mean return",
    "rollout/ep_len_mean": "mean training episode length",
    "adversary/victim_return_mean": "the victim's mean return under the adversary (= −rollout/ep_rew_mean)",
    "train/approx_kl": "PPO", "train/explained_variance": "PPO", "train/std": "policy σ in u units",
}


def _clone_into(model, venv, demos: dict[str, Any], seed: int, **kw) -> dict[str, Any]:
    """Fit ``model``'s actor to the demonstrations (``distill.behaviour_clone``) and start ``venv``'s observation
    statistics from theirs; returns the card's record of it."""
    from robust_rl.train.distill import behaviour_clone

    bc = behaviour_clone(model, demos["X"], demos["U"], seed=seed, clip_obs=venv.clip_obs, epsilon=venv.epsilon,
                         **kw)
    venv.obs_rms.mean, venv.obs_rms.var, venv.obs_rms.count = bc.pop("obs_mean"), bc.pop("obs_var"), bc["count"]
    return {"demos": demos["stats"], "behaviour_cloning": bc}


def _write_card(path: Path, data: dict) -> None:
    atomic_write(path, json.dumps(data, indent=1))


def save_adversary(model, vecnorm, out: Path, card: dict[str, Any]) -> Path:
    """Write adversary.zip (SB3, without optimizer state is not possible: kept as SB3 saves it), obs_norm.npz
    and card.json into ``out`` (atomically per file)."""
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "adversary.zip") as tmp:
        model.save(tmp, exclude=["env", "tensorboard_log"])
    if vecnorm is not None:
        rms = vecnorm.obs_rms
        with atomic_path(out / "obs_norm.npz") as tmp:
            np.savez(tmp, mean=rms.mean, var=rms.var, epsilon=np.float64(vecnorm.epsilon),
                     clip_obs=np.float64(vecnorm.clip_obs))
    _write_card(out / "card.json", card)
    return out


def train_adversary(victim, env_id: str, *, budgets, horizon: int = 5, spatial="l2", temporal="l2",
                    timesteps: int = 300_000, seed: int = 0, out, victim_sha256: str | None = None,
                    progress: bool = False, per_step: bool = False, n_envs: int = 4, init_candidates: int = 16,
                    init_episodes: int | None = None, init_max_steps: int | None = 400, checkpoints: int = 4,
                    command: str | None = None,
                    victim_name: str | None = None, ppo_kwargs: dict | None = None,
                    policy_kwargs: dict | None = None, select_episodes: int = 4, init: str = "per-budget",
                    distill_episodes: int = 2, plan_options: dict | None = None,
                    distill_max_steps: int | None = None, critic_warmup: int = 0,
                    select_per_budget: bool = True) -> Path:
    """Train a δ-adversary against ``victim`` (a Victim, or an agent spec for ``load_agent``) on ``env_id``.

    budgets: the window budget B, or several (budget-conditioned: one adversary for the whole grid).
    init: "constant" (the constant-δ start above), "per-budget" (a budget-conditioned adversary starts from a
    constant u searched at each budget of the grid, cloned into the policy as a function of the budget feature;
    ``robust_rl.train.distill.collect_constant_demos``) or "plan" (the constant start, then behaviour cloning of
    ``PlanAttack`` on ``distill_episodes`` training episodes per budget; windowed threat models only).
    select_episodes / select_per_budget: the selection's training episodes per budget, and whether it picks
    the best checkpoint at each budget of a conditioned grid (``LearnedAttack`` then plays that one there).
    critic_warmup: the first this many PPO updates train the value function only (the actor is frozen at its
    start), so that the policy's first steps follow advantages of a critic that knows the start's values.
    Returns ``out`` holding adversary.zip, obs_norm.npz, card.json and checkpoints/step_<N>/ folders."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    if isinstance(victim, (str, Path)):
        from robust_rl.agents import load_agent

        victim_name = victim_name or str(victim)
        victim = load_agent(victim)
    if isinstance(timesteps, bool) or not isinstance(timesteps, (int, np.integer)) or timesteps < 1:
        raise UserError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    budgets = (float(budgets),) if np.isscalar(budgets) else tuple(float(b) for b in budgets)
    init_mode = init
    if init_mode not in INIT_MODES:
        raise UserError(f"init must be one of {', '.join(map(repr, INIT_MODES))}, got {init_mode!r}")
    if init_mode == "plan" and per_step:
        raise UserError("init='plan' clones the planning attack, which uses window budgets; drop per_step or "
                         "use init='constant'")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if victim_sha256 is None and getattr(victim, "path", None):
        victim_sha256 = sha256_file(victim.path)
    spatial, temporal = norm_name(spatial), norm_name(temporal)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    torch.set_num_threads(1)
    env_kw = {"budgets": budgets, "horizon": horizon, "spatial": spatial, "temporal": temporal, "per_step": per_step}

    def factory(i):
        return lambda: AdversaryEnv(env_id, victim, seed=seed * 1000 + i, **env_kw)

    probe = factory(0)()
    d, conditioned, scale = probe.action_dim, probe.conditioned, probe.budget_scale
    probe.close()
    init = None
    if init_candidates:
        top = tuple(sorted(budgets)[-2:])  # the direction matters most where the budget bites
        init = constant_search(factory(0), d=d, horizon=1 if per_step else horizon, spatial=spatial,
                               temporal=temporal, budgets=top, candidates=init_candidates, seed=seed,
                               episodes=init_episodes or 2, max_steps=init_max_steps)
        init["budgets"] = list(top)
    venv = DummyVecEnv([factory(i) for i in range(n_envs)])
    venv.seed(seed * 1000)
    venv = VecNormalize(VecMonitor(venv), norm_obs=True, norm_reward=True,
                        gamma=float((ppo_kwargs or {}).get("gamma", PPO_DEFAULTS["gamma"])))
    pol = {**POLICY_DEFAULTS, **(policy_kwargs or {})}
    act_fn = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pol["activation"]]
    hp = {**PPO_DEFAULTS, **(ppo_kwargs or {})}
    tb_dir = out / "tb"
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, tensorboard_log=str(tb_dir),
                policy_kwargs={"net_arch": list(pol["net_arch"]), "activation_fn": act_fn,
                               "log_std_init": float(pol["log_std_init"])}, **hp)
    if init is not None:
        with torch.no_grad():
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.copy_(torch.as_tensor(init["u"], dtype=torch.float32))
    distill = None
    if init_mode == "per-budget" and init is not None and conditioned:
        from robust_rl.train.distill import collect_constant_demos

        per = [constant_search(factory(0), d=d, horizon=1 if per_step else horizon, spatial=spatial,
                               temporal=temporal, budgets=(b,),
                               candidates=init_candidates, seed=seed, episodes=init_episodes or 2,
                               max_steps=init_max_steps) for b in budgets]
        demos = collect_constant_demos(factory(0), budgets, [r["u"] for r in per], seed=seed,
                                       max_steps=init_max_steps)
        distill = {"per_budget_search": [{"budget": b, **r} for b, r in zip(budgets, per)],
                   **_clone_into(model, venv, demos, seed, only_feature=demos["X"].shape[1] - 1)}
    if init_mode == "plan":
        from robust_rl.train.distill import collect_plan_demos

        demos = collect_plan_demos(victim, env_id, budgets=budgets, horizon=horizon, spatial=spatial,
                                   temporal=temporal, budget_scale=scale if conditioned else None,
                                   episodes=distill_episodes, seed=seed, plan_options=plan_options,
                                   universal_u=None if init is None else init["u"], max_steps=distill_max_steps)
        distill = _clone_into(model, venv, demos, seed)

    card: dict[str, Any] = {
        "kind": CARD_KIND, "version": 1, "env_id": env_id,
        "victim": {"name": victim_name or getattr(victim, "name", "victim"), "algo": getattr(victim, "algo", None),
                   "sha256": victim_sha256},
        "threat": {"spatial": spatial, "temporal": temporal, "horizon": 1 if per_step else int(horizon),
                   "per_step": bool(per_step), "relative": False, "budgets": list(budgets),
                   "budget_conditioned": bool(conditioned), "budget_scale": scale,
                   "map": "delta = P_cap(B * clip(u, -1, 1)); cap = remaining window budget (LAS accounting)"
                          if not per_step else "delta = P_{l_ps ball(b)}(b * clip(u, -1, 1))"},
        "observation": {"features": list(OBS_FEATURES) + (["budget_over_scale"] if conditioned else []),
                        "dim": int(probe.observation_space.shape[0]), "action_dim": d,
                        "normalised_by": "VecNormalize of its own training (obs_norm.npz)"},
        "reward": "minus the env reward (no shaping)",
        "policy": {"algo": "ppo", "net_arch": list(pol["net_arch"]), "activation": pol["activation"],
                   "log_std_init": float(pol["log_std_init"])},
        "training": {"timesteps": int(timesteps), "seed": int(seed), "n_envs": int(n_envs), "ppo": hp,
                     "episode_seed_streams": [seed * 1000 + i for i in range(n_envs)],
                     "episode_seeds": "training_seeds(stream, n): values in [2^31, 2^32), disjoint from "
                                      "evaluation seeds (< 2^31 - 1)", "init_search": init, "torch_threads": 1,
                     "init": init_mode, "distill": distill, "critic_warmup": int(critic_warmup)},
        "tensorboard": {"dir": "tb", "keys": TENSORBOARD_KEYS},
        "curve": [], "checkpoints": [], "command": command,
    }
    marks = sorted({int(round(timesteps * k / checkpoints)) for k in range(1, checkpoints)}) if checkpoints > 1 else []

    actor = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters(),
             model.policy.log_std]
    rollouts = [0]

    class Curve(BaseCallback):
        def _on_training_start(self) -> None:
            for param in actor:  # the critic learns the start's values first (critic_warmup updates)
                param.requires_grad_(critic_warmup <= 0)

        def _on_step(self) -> bool:
            if marks and self.num_timesteps >= marks[0]:
                step = marks.pop(0)
                sub = out / "checkpoints" / f"step_{step}"
                save_adversary(self.model, venv, sub, {**card, "training": {**card["training"], "timesteps": step},
                                                       "checkpoint_of": "..", "curve": list(card["curve"])})
                card["checkpoints"].append({"timesteps": step, "path": f"checkpoints/step_{step}"})
            return True

        def _on_rollout_end(self) -> None:
            rollouts[0] += 1  # the PPO update that follows is number rollouts[0]
            for param in actor:
                param.requires_grad_(rollouts[0] > critic_warmup)
            buf = self.model.ep_info_buffer
            if buf:
                ret = -float(np.mean([e["r"] for e in buf]))
                self.logger.record("adversary/victim_return_mean", ret)
                card["curve"].append({"timesteps": int(self.num_timesteps), "victim_return_mean": round(ret, 3),
                                      "ep_len_mean": round(float(np.mean([e["l"] for e in buf])), 1),
                                      "episodes": len(buf), "wall_s": round(time.perf_counter() - t_wall, 1)})

    if tb_dir.exists():
        shutil.rmtree(tb_dir)
    if distill is not None:  # the cloned start is a candidate of the selection (step 0)
        save_adversary(model, venv, out / "checkpoints" / "step_0",
                       {**card, "training": {**card["training"], "timesteps": 0}, "checkpoint_of": "..", "curve": []})
        card["checkpoints"].append({"timesteps": 0, "path": "checkpoints/step_0"})
    model.learn(total_timesteps=int(timesteps), callback=Curve(), progress_bar=bool(progress), tb_log_name="ppo")
    card["training"]["wall_s"] = round(time.perf_counter() - t_wall, 1)
    card["training"]["cpu_s"] = round(time.process_time() - t_cpu, 1)
    card["training"]["env_steps"] = int(model.num_timesteps)
    save_adversary(model, venv, out, card)
    venv.close()
    if select_episodes:
        add_selection(out, victim, episodes=select_episodes, seed=seed, per_budget=select_per_budget)
    return out


def add_selection(out, victim, *, episodes: int = 2, seed: int = 0, per_budget: bool = False) -> dict[str, Any]:
    """Make ``out``'s adversary the best of its checkpoints on training seeds (``select_checkpoint``): adds
    the step-0 checkpoint (the constant-δ start: output weights zero, bias u0 — rebuilt from the final model
    if missing) and the final policy as checkpoints, copies the chosen one to ``out``, records it in the card."""
    import torch
    from stable_baselines3 import PPO

    out = Path(out)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    card = json.loads((out / "card.json").read_text())
    paths = {c["path"] for c in card["checkpoints"]}
    steps = int(card["training"].get("env_steps", card["training"]["timesteps"]))
    final = f"checkpoints/step_{steps}"
    if final not in paths:
        (out / final).mkdir(parents=True, exist_ok=True)
        for name in ("adversary.zip", "obs_norm.npz"):
            if (out / name).is_file():
                shutil.copyfile(out / name, out / final / name)
        _write_card(out / final / "card.json", {**card, "checkpoints": []})
        card["checkpoints"].append({"timesteps": steps, "path": final})
    u0 = (card["training"].get("init_search") or {}).get("u")
    # the constant-δ start (output weights zero, bias u0) is step 0, or beside a cloned step 0 (init="plan")
    cloned = card["training"].get("init") in ("plan", "per-budget") and card["training"].get("distill")
    name = "checkpoints/constant" if cloned else "checkpoints/step_0"
    if name not in paths and u0 is not None:
        model = PPO.load(out / "adversary.zip", device="cpu")
        with torch.no_grad():
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.copy_(torch.as_tensor(u0, dtype=torch.float32))
        zero = out / name
        zero.mkdir(parents=True, exist_ok=True)
        model.save(zero / "adversary.zip")  # obs normalisation is irrelevant: the mean is the bias
        _write_card(zero / "card.json", {**card, "checkpoints": [], "curve": [],
                                          "training": {**card["training"], "timesteps": 0}})
        card["checkpoints"].insert(0, {"timesteps": 0, "path": name})
    card["selection"] = select_checkpoint(victim, card["env_id"], out, card, episodes=episodes, seed=seed,
                                          per_budget=per_budget)
    best = out / card["selection"]["chosen"]
    for name in ("adversary.zip", "obs_norm.npz"):
        if (best / name).is_file():
            with atomic_path(out / name) as tmp:
                shutil.copyfile(best / name, tmp)
        elif name == "obs_norm.npz" and (out / name).is_file():
            (out / name).unlink()
    card["selection"]["wall_s"] = round(time.perf_counter() - t_wall, 1)
    card["selection"]["cpu_s"] = round(time.process_time() - t_cpu, 1)
    _write_card(out / "card.json", card)
    return card


def select_checkpoint(victim, env_id: str, out: Path, card: dict[str, Any], *, episodes: int = 2,
                      seed: int = 0, per_budget: bool = False) -> dict[str, Any]:
    """Pick the checkpoint (step 0 = the constant-δ start, ..., final) whose deterministic policy gives the
    victim the lowest mean return on ``episodes`` training episodes per budget of the grid (seed stream
    seed·1000 + 998, in [2^31, 2^32): never evaluation seeds). PPO's stochastic training return is not the
    attack's strength, and it can drift below its start; this is SB3's best-model selection on training seeds.
    ``per_budget`` (a budget-conditioned grid): also the best checkpoint at each budget on that budget's
    episodes (``per_budget`` in the result; ``LearnedAttack`` at a grid budget then plays that checkpoint)."""
    threat = card["threat"]
    budgets = threat["budgets"]
    seeds = training_seeds(seed * 1000 + 998, episodes * len(budgets))
    env = AdversaryEnv(env_id, victim, budgets=budgets, horizon=threat["horizon"], spatial=threat["spatial"],
                       temporal=threat["temporal"], per_step=threat["per_step"],
                       conditioned=threat["budget_conditioned"], budget_scale=threat["budget_scale"])
    scores, by_budget = {}, {f"{b:g}": {} for b in budgets}
    for ck in card["checkpoints"]:
        policy = make_attack("learned", budget=budgets[0], horizon=threat["horizon"], spatial=threat["spatial"],
                             temporal=threat["temporal"], adversary=out / ck["path"], per_step=threat["per_step"])
        total, per = 0.0, {k: 0.0 for k in by_budget}
        for i, s in enumerate(seeds):
            x, _ = env.reset(options={"episode_seed": int(s), "budget": budgets[i % len(budgets)]})
            ret, done = 0.0, False
            while not done:
                x, r, term, trunc, _ = env.step(np.clip(policy.policy_mean(x[None])[0], -1, 1))
                total -= r  # (accumulated per step, as before per-budget scores existed)
                ret -= r
                done = term or trunc
            per[f"{budgets[i % len(budgets)]:g}"] += ret / episodes
        scores[ck["path"]] = round(total / len(seeds), 2)
        for k, v in per.items():
            by_budget[k][ck["path"]] = round(v, 2)
    env.close()
    chosen = min(scores, key=scores.get)
    out_sel = {"chosen": chosen, "victim_return_on_training_seeds": scores, "episodes_per_budget": episodes,
               "seed_stream": seed * 1000 + 998, "deterministic_policy": True}
    if per_budget and threat.get("budget_conditioned") and len(budgets) > 1:
        out_sel["per_budget"] = {k: {"chosen": min(v, key=v.get), "victim_return_on_training_seeds": v}
                                 for k, v in by_budget.items()}
    return out_sel
