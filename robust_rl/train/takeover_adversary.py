"""``train_takeover_adversary``: PPO on ``TakeoverEnv`` against a frozen victim; writes the ā adversary's folder.

The adversary of the takeover kinds (Tessler et al., ICML 2019): under PR-MDP its ā replaces the agent's action
with probability α per step, under NR-MDP the executed action is (1 − α)a + αā. One adversary serves a whole α
grid (α-conditioned: α is an input feature, drawn per episode from the grid). Its MDP, reward (minus the victim's)
and the takeover itself are ``robust_rl.train.takeover_env``'s, which runs the attack classes.

Defaults (``TAKEOVER_PPO``, ``TAKEOVER_POLICY``): 4 env copies in a DummyVecEnv, VecMonitor, VecNormalize over the
adversary's input and reward (its statistics are saved as ``obs_norm.npz`` and applied by the loader); PPO
MlpPolicy [64, 64] tanh, n_steps 512 per env, batch 256, 5 epochs, γ = 0.99, λ = 0.95, lr 3e-4, clip 0.2, no
entropy bonus, log_std_init −0.5 (σ ≈ 0.6 in u units: ā may lie anywhere in the box, so exploring costs no
budget, unlike the δ adversary's noise); one torch thread.

Start (``init``, default "universal"): before PPO, the constant ā's of the universal search
(``robust_rl.attacks.takeover.fixed_candidates``: the box's centre, each actuator at either end, the corners) are
scored on training episodes at the grid's largest α (``init_episodes`` each, the first ``init_max_steps`` steps),
and the actor starts at the best: its output weights zero, its output bias that ā in u units, saved as the
checkpoint ``step_0``. So PPO starts from the universal ā and selection can keep it; an ā policy that cannot
beat it is undertrained. ``init="none"``: PPO's own initialisation.

Selection (``select_episodes`` per α, default 1): the saved adversary is the best of the checkpoints (with
``step_0``) and the final policy, each read back through the loader (``load_takeover_adversary``) and played
deterministically on training episodes; the card's ``selection`` has every candidate's score. ``per_alpha=True``
adds one constant start per α of the grid (``checkpoints/constant_alpha_<α>``) to the candidates and also picks the
best candidate at each α on that α's episodes (``selection.per_alpha``), which the loader plays at that α: so at
every grid α the adversary is at least the best constant ā of its own fit on training seeds (the leaderboard's
tracks do not use it yet: their adversary is part of the protocol).

Seeds: PPO ``seed``; env i's episodes from the ``training_seeds`` stream seed·1000 + i (its α draws from a stream
of their own), the start's from stream seed·1000 + 997, selection episodes from stream seed·1000 + 998: all in
[2^31, 2^32), disjoint from evaluation seeds.

The folder (``save_adversary``, as the δ adversary's): adversary.zip, obs_norm.npz, card.json (kind, env_id,
victim, threat: kind and α grid, observation layout, policy, training settings and cost, the training curve,
checkpoints, selection) and checkpoints/step_<N>/ folders of the same layout.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks.takeover_learned import CARD_KIND, OBS_FEATURES, load_takeover_adversary
from robust_rl.errors import UserError
from robust_rl.io import atomic_path, sha256_file
from robust_rl.train.adversary import _write_card, save_adversary
from robust_rl.train.adversary_env import training_seeds
from robust_rl.train.takeover_env import TakeoverEnv, check_alphas

__all__ = ["TAKEOVER_PPO", "TAKEOVER_POLICY", "INIT_MODES", "train_takeover_adversary", "constant_start",
           "check_counts", "learn_with_checkpoints", "publish_chosen", "resolve_victim", "select_takeover"]

TAKEOVER_PPO: dict[str, Any] = {"n_steps": 512, "batch_size": 256, "n_epochs": 5, "gamma": 0.99, "gae_lambda": 0.95,
                                "learning_rate": 3e-4, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5,
                                "max_grad_norm": 0.5}
TAKEOVER_POLICY: dict[str, Any] = {"net_arch": [64, 64], "activation": "tanh", "log_std_init": -0.5}
INIT_MODES = ("universal", "none")
_EXECUTED = {"pr-mdp": "abar with probability alpha per step (the coin of PRMDPAttack), else a",
             "nr-mdp": "(1 - alpha) * clip(a) + alpha * abar at every step (NRMDPAttack)"}


def train_takeover_adversary(victim, env_id: str, *, kind: str, alphas, timesteps: int = 60_000, seed: int = 0,
                             out, victim_sha256: str | None = None, victim_name: str | None = None,
                             n_envs: int = 4, checkpoints: int = 4, select_episodes: int = 1,
                             ppo_kwargs: dict | None = None, policy_kwargs: dict | None = None,
                             init: str = "universal", init_episodes: int = 1, init_max_steps: int = 400,
                             per_alpha: bool = False, progress: bool = False, command: str | None = None) -> Path:
    """Train an ā adversary of ``kind`` ("pr-mdp" or "nr-mdp") against ``victim`` (a Victim, or an agent spec for
    ``load_agent``) on ``env_id`` over the α grid ``alphas``; returns ``out`` (module doc for the folder)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    alphas = check_alphas(alphas, kind)
    if isinstance(timesteps, bool) or not isinstance(timesteps, int | np.integer) or timesteps < 1:
        raise UserError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    if init not in INIT_MODES:
        raise UserError(f"init must be one of {', '.join(INIT_MODES)}, got {init!r}")
    if per_alpha and init != "universal":
        raise UserError("per_alpha selection keeps one constant start per α: use init='universal'")
    check_counts(n_envs=n_envs, checkpoints=checkpoints, init_episodes=init_episodes, init_max_steps=init_max_steps)
    victim, victim_name, victim_sha256 = resolve_victim(victim, victim_name, victim_sha256)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    torch.set_num_threads(1)

    def factory(i):
        return lambda: TakeoverEnv(env_id, victim, kind=kind, alphas=alphas, seed=seed * 1000 + i)

    venv = VecNormalize(VecMonitor(DummyVecEnv([factory(i) for i in range(n_envs)])), norm_obs=True,
                        norm_reward=True, gamma=float({**TAKEOVER_PPO, **(ppo_kwargs or {})}["gamma"]))
    pol = {**TAKEOVER_POLICY, **(policy_kwargs or {})}
    hp = {**TAKEOVER_PPO, **(ppo_kwargs or {})}
    act_fn = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pol["activation"]]
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": list(pol["net_arch"]), "activation_fn": act_fn,
                               "log_std_init": float(pol["log_std_init"])}, **hp)
    venv.seed(seed * 1000)  # after PPO's own env.seed(seed): env i's episodes are stream seed * 1000 + i
    probe = venv.venv.venv.envs[0]
    card: dict[str, Any] = {
        "kind": CARD_KIND, "version": 1, "env_id": env_id,
        "victim": {"name": victim_name or getattr(victim, "name", "victim"), "algo": getattr(victim, "algo", None),
                   "sha256": victim_sha256},
        "threat": {"kind": kind, "alphas": list(alphas), "alpha_conditioned": len(alphas) > 1, "units": "unit",
                   "map": "abar = low + (clip(u, -1, 1) + 1) * (high - low) / 2", "executed": _EXECUTED[kind]},
        "observation": {"features": list(OBS_FEATURES), "dim": int(probe.observation_space.shape[0]),
                        "action_dim": probe.action_dim,
                        "normalised_by": "VecNormalize of its own training (obs_norm.npz)"},
        "reward": "minus the env reward (no shaping)",
        "policy": {"algo": "ppo", **{k: pol[k] for k in ("net_arch", "activation", "log_std_init")}},
        "training": {"timesteps": int(timesteps), "seed": int(seed), "n_envs": int(n_envs), "ppo": hp,
                     "episode_seed_streams": [seed * 1000 + i for i in range(n_envs)],
                     "episode_seeds": "training_seeds(stream, n): values in [2^31, 2^32), disjoint from evaluation "
                                      "seeds (< 2^31 - 1)", "torch_threads": 1},
        "curve": [], "checkpoints": [], "command": command,
    }
    if init == "universal":  # the actor starts at the best constant ā (module doc), kept as checkpoint step_0
        start = constant_start(victim, env_id, kind=kind, alpha=max(alphas), seed=seed, episodes=init_episodes,
                               max_steps=init_max_steps)
        with torch.no_grad():
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.copy_(torch.as_tensor(start["u"], dtype=torch.float32))
        card["training"]["init"] = {"mode": init, **start}
        save_adversary(model, venv, out / "checkpoints" / "step_0",
                       {**card, "training": {**card["training"], "timesteps": 0}, "checkpoint_of": ".."})
        card["checkpoints"].append({"timesteps": 0, "path": "checkpoints/step_0"})
        if per_alpha:  # one constant start per α of the grid, each a candidate of that α's selection
            starts = []
            for alpha in alphas:
                one = constant_start(victim, env_id, kind=kind, alpha=alpha, seed=seed, episodes=init_episodes,
                                     max_steps=init_max_steps)
                with torch.no_grad():
                    model.policy.action_net.bias.copy_(torch.as_tensor(one["u"], dtype=torch.float32))
                path = f"checkpoints/constant_alpha_{alpha:g}"
                save_adversary(model, venv, out / path, {**card, "training": {**card["training"], "timesteps": 0},
                                                         "checkpoint_of": "..", "constant_for_alpha": alpha})
                card["checkpoints"].append({"timesteps": 0, "path": path, "alpha": alpha})
                starts.append(one)
            card["training"]["init"]["per_alpha"] = starts
            with torch.no_grad():  # PPO still starts from the largest α's constant
                model.policy.action_net.bias.copy_(torch.as_tensor(start["u"], dtype=torch.float32))
    else:
        card["training"]["init"] = {"mode": init}
    learn_with_checkpoints(model, venv, out, card, timesteps=int(timesteps), checkpoints=int(checkpoints),
                           started=(t_wall, t_cpu), progress=progress)
    venv.close()
    if select_episodes:
        card["selection"] = select_takeover(victim, env_id, out, card, episodes=select_episodes, seed=seed,
                                            per_alpha=per_alpha)
    else:
        card["selection"] = {"chosen": card["checkpoints"][-1]["path"], "episodes_per_alpha": 0}
    return publish_chosen(out, card)


def check_counts(**counts) -> None:
    """Each keyword an integer >= 1, else a one-line UserError naming it."""
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise UserError(f"{name} must be an integer >= 1, got {value!r}")


def resolve_victim(victim, name: str | None, sha256: str | None):
    """(victim, its name, its file's sha256): an agent spec is loaded with ``load_agent`` (its spec the name)."""
    if isinstance(victim, str | Path):
        from robust_rl.agents import load_agent

        name = name or str(victim)
        victim = load_agent(victim)
    if sha256 is None and getattr(victim, "path", None):
        sha256 = sha256_file(victim.path)
    return victim, name, sha256


def learn_with_checkpoints(model, venv, out: Path, card: dict[str, Any], *, timesteps: int, checkpoints: int,
                           started: tuple[float, float], progress: bool = False) -> int:
    """``model.learn`` for ``timesteps``, appending the training curve (the victim's mean return per rollout) to
    ``card["curve"]`` and saving ``checkpoints − 1`` evenly spaced ``checkpoints/step_<N>`` folders, then the final
    one (each recorded in ``card["checkpoints"]``); ``card["training"]`` gains the steps taken and the wall and CPU
    seconds since ``started`` (perf_counter, process_time). Returns the steps taken."""
    from stable_baselines3.common.callbacks import BaseCallback

    marks = sorted({int(round(timesteps * k / checkpoints)) for k in range(1, checkpoints)})

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            if marks and self.num_timesteps >= marks[0]:
                step = marks.pop(0)
                save_adversary(self.model, venv, out / "checkpoints" / f"step_{step}",
                               {**card, "training": {**card["training"], "timesteps": step}, "checkpoint_of": "..",
                                "curve": list(card["curve"])})
                card["checkpoints"].append({"timesteps": step, "path": f"checkpoints/step_{step}"})
            return True

        def _on_rollout_end(self) -> None:
            buf = self.model.ep_info_buffer
            if buf:
                card["curve"].append({"timesteps": int(self.num_timesteps),
                                      "victim_return_mean": round(-float(np.mean([e["r"] for e in buf])), 3),
                                      "ep_len_mean": round(float(np.mean([e["l"] for e in buf])), 1),
                                      "episodes": len(buf)})

    model.learn(total_timesteps=int(timesteps), callback=Curve(), progress_bar=bool(progress))
    steps = int(model.num_timesteps)
    card["training"].update(env_steps=steps, wall_s=round(time.perf_counter() - started[0], 1),
                            cpu_s=round(time.process_time() - started[1], 1))
    save_adversary(model, venv, out / "checkpoints" / f"step_{steps}", {**card, "checkpoint_of": ".."})
    card["checkpoints"].append({"timesteps": steps, "path": f"checkpoints/step_{steps}"})
    return steps


def publish_chosen(out: Path, card: dict[str, Any]) -> Path:
    """Copy the selected checkpoint's adversary.zip and obs_norm.npz to the folder's top (atomically) and write its
    card; returns ``out``."""
    for name in ("adversary.zip", "obs_norm.npz"):
        with atomic_path(out / name) as tmp:
            shutil.copyfile(out / card["selection"]["chosen"] / name, tmp)
    _write_card(out / "card.json", card)
    return out


def constant_start(victim, env_id: str, *, kind: str, alpha: float, seed: int = 0, episodes: int = 1,
                   max_steps: int = 400) -> dict[str, Any]:
    """The best constant ā of the universal search's candidates (``fixed_candidates``) against ``victim`` at
    ``alpha``: each played (in u units, as the trained policy plays it) on ``episodes`` training episodes of stream
    seed·1000 + 997, for at most ``max_steps`` steps each; the lowest mean victim return wins (ties: the first
    candidate). Returns ``{"u", "abar", "alpha", "victim_return", "candidates", "episodes", "max_steps"}``."""
    from robust_rl.attacks.takeover import fixed_candidates

    env = TakeoverEnv(env_id, victim, kind=kind, alphas=(alpha,))
    low, high = env.low, env.high
    seeds = training_seeds(seed * 1000 + 997, episodes)
    scores = []
    try:
        for abar in fixed_candidates(low, high):
            u = 2.0 * (abar - low) / (high - low) - 1.0
            total = 0.0
            for s in seeds:
                env.reset(options={"episode_seed": int(s), "alpha": float(alpha)})
                for _ in range(int(max_steps)):
                    _, r, term, trunc, _ = env.step(u)
                    total -= r
                    if term or trunc:
                        break
            scores.append((round(total / len(seeds), 3), u, abar))
    finally:
        env.close()
    best = min(range(len(scores)), key=lambda i: scores[i][0])
    value, u, abar = scores[best]
    return {"u": [float(x) for x in u], "abar": [float(x) for x in abar], "alpha": float(alpha),
            "victim_return": value, "candidates": len(scores), "episodes": int(episodes), "max_steps": int(max_steps),
            "seed_stream": seed * 1000 + 997}


def select_takeover(victim, env_id: str, out: Path, card: dict[str, Any], *, episodes: int = 1,
                    seed: int = 0, per_alpha: bool = False) -> dict[str, Any]:
    """The checkpoint whose deterministic ā policy (read back by the loader) gives the victim the lowest mean
    return on ``episodes`` training episodes per α of the grid (stream seed·1000 + 998); ties go to the later
    checkpoint (more training). ``per_alpha``: also the best checkpoint at each α on that α's episodes
    (``per_alpha``: {str(α): path}), which the loader plays at that α."""
    t_wall = time.perf_counter()
    alphas = card["threat"]["alphas"]
    seeds = training_seeds(seed * 1000 + 998, episodes * len(alphas))
    env = TakeoverEnv(env_id, victim, kind=card["threat"]["kind"], alphas=alphas)
    scores, by_alpha = {}, {}
    try:
        for ck in card["checkpoints"]:
            policy = load_takeover_adversary(out / ck["path"], alpha=alphas[0], kind=card["threat"]["kind"])
            total, parts = 0.0, dict.fromkeys(range(len(alphas)), 0.0)
            for i, s in enumerate(seeds):
                x, _ = env.reset(options={"episode_seed": int(s), "alpha": alphas[i % len(alphas)]})
                done = False
                while not done:
                    x, r, term, trunc, _ = env.step(np.clip(policy.forward(x[None])[0], -1.0, 1.0))
                    total -= r
                    parts[i % len(alphas)] -= r
                    done = term or trunc
            scores[ck["path"]] = round(total / len(seeds), 3)
            by_alpha[ck["path"]] = [round(v / episodes, 3) for v in parts.values()]
    finally:
        env.close()
    best = min(scores.values())
    chosen = [p for p, v in scores.items() if v == best][-1]
    out_card = {"chosen": chosen, "victim_return_on_training_seeds": scores, "episodes_per_alpha": int(episodes),
                "seed_stream": seed * 1000 + 998, "deterministic_policy": True}
    if per_alpha:
        pick = {}
        for j, alpha in enumerate(alphas):
            low = min(v[j] for v in by_alpha.values())
            pick[f"{alpha:g}"] = [p for p, v in by_alpha.items() if v[j] == low][-1]
        out_card.update(per_alpha=pick, victim_return_per_alpha=by_alpha)
    out_card["wall_s"] = round(time.perf_counter() - t_wall, 1)
    return out_card
