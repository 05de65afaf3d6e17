"""``evaluate()``: one victim, one env, one attack (or none) over a fixed list of episode seeds.

Episodes run as one vectorised batch (``n_envs`` envs stepped together; forks of env servers step
concurrently). The seed list depends only on ``seed`` and ``episodes``, so every attack sees the same
initial states. Per episode the result records the return, the length and what the attack spent: ℓ1 and ℓ2
of the projected δ over the episode, the largest window norm (LAS: the window's temporal norm of per-step
spatial norms, which never exceeds B; random/MAS: the largest per-step spatial norm, never above b), the
perturbation lost to clipping, and the attack mass per action dimension.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from robust_rl.attacks.base import Attack, apply, check_actions
from robust_rl.errors import UserError
from robust_rl.eval.result import EvalResult


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The fixed episode seed list for (seed, episodes): a prefix-stable SeedSequence draw."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserError(f"seed must be an integer >= 0, got {seed!r}")
    states = np.random.SeedSequence(int(seed)).generate_state(int(episodes), dtype=np.uint32)
    return [int(s % (2**31 - 1)) for s in states]


class _Accumulators:
    def __init__(self, n: int, d: int, horizon: int, ps: float, pt: float, start_step: int = 0):
        self.ret = np.zeros(n)
        self.length = np.zeros(n, dtype=np.int64)
        self.l1 = np.zeros(n)
        self.l2sq = np.zeros(n)
        self.clip = np.zeros(n)
        self.mass = np.zeros((n, d))
        self.window = np.zeros(n)  # running window accumulator: Σ u^pt
        self.window_max = np.zeros(n)
        self.horizon, self.ps, self.pt, self.start_step = horizon, ps, pt, start_step

    def clear(self, rows) -> None:
        for arr in (self.ret, self.length, self.l1, self.l2sq, self.clip, self.mass, self.window, self.window_max):
            arr[rows] = 0

    def add(self, rows, reward, delta, executed_delta) -> None:
        absd = np.abs(delta)
        sq = (delta * delta).sum(-1)
        self.ret[rows] += reward
        self.l1[rows] += absd.sum(-1)
        self.l2sq[rows] += sq
        lost = delta - executed_delta
        self.clip[rows] += np.sqrt((lost * lost).sum(-1))
        self.mass[rows] += absd
        u = np.sqrt(sq) if self.ps == 2.0 else absd.sum(-1) if self.ps == 1.0 else absd.max(-1)
        fresh = (self.length[rows] - self.start_step) % self.horizon == 0
        window = np.where(fresh, 0.0, self.window[rows])
        if self.pt == math.inf:
            window = np.maximum(window, u)
            norm = window
        else:
            window = window + u**self.pt
            norm = window if self.pt == 1.0 else window ** (1.0 / self.pt)
        self.window[rows] = window
        self.window_max[rows] = np.maximum(self.window_max[rows], norm)
        self.length[rows] += 1


def _make_envs(env_id: str, n: int, snapshot: str, env_kwargs: dict | None, victim=None):
    """Exact envs; a victim with ``make_env`` (agents.victims.Victim) adds what its folder names: env_kwargs
    and its observation pipeline (time feature, frame stack)."""
    from robust_rl.envs import make_env

    make = getattr(victim, "make_env", None) or make_env
    return [make(env_id, snapshot=snapshot, **(env_kwargs or {})) for _ in range(n)]


def _step_all(envs, slots, actions):
    remote = [hasattr(envs[s], "step_async") for s in slots]
    results = [None] * len(slots)
    for i, s in enumerate(slots):
        if remote[i]:
            envs[s].step_async(actions[i])
    for i, s in enumerate(slots):
        results[i] = envs[s].step_wait() if remote[i] else envs[s].step(actions[i])
    return results


def evaluate(
    victim,
    env_id: str,
    attack: Attack | None = None,
    *,
    episodes: int = 10,
    seed: int = 0,
    deterministic: bool = True,
    n_envs: int | None = None,
    max_steps: int | None = None,
    trace: bool = False,
    snapshot: str = "auto",
    env_kwargs: dict | None = None,
    progress: bool | Callable[[int, int], None] = False,
    agent_name: str | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes of ``victim`` on ``env_id`` under ``attack`` (None = nominal).

    deterministic: nominal actions are the policy mean / greedy action (default) or sampled.
    n_envs: episodes run in parallel (default min(episodes, 16)). max_steps: optional cap per episode.
    trace: also record per-step δ (for the ‖δ_t‖-over-time and per-dimension figures).
    progress: True for a progress bar, or a callback ``f(done_episodes, episodes)``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise UserError(f"episodes must be an integer >= 1, got {episodes!r}")
    seeds = episode_seeds(seed, episodes)
    n = int(min(episodes, n_envs or 16))
    envs = _make_envs(env_id, n, snapshot, env_kwargs, victim)
    try:
        victim.check_env(envs[0], env_id)
        return _run(victim, env_id, attack, envs, seeds, seed=seed, deterministic=deterministic,
                    max_steps=max_steps, trace=trace, progress=progress, agent_name=agent_name)
    finally:
        for env in envs:
            env.close()


def rollout_data(victim, env_id: str, seeds, attack: Attack | None = None, *, deterministic: bool = True,
                 n_envs: int | None = None, max_steps: int | None = None, snapshot: str = "auto",
                 agent_name: str | None = None) -> list[dict]:
    """The episodes of ``seeds`` (any seed list, e.g. training seeds) run by ``evaluate``'s own loop, as data: per
    episode ``{"seed", "obs" (T, *obs_shape): the observation each action was taken in, "rewards" (T,),
    "terminated", "return"}``. For fits on the victim's own rollouts (``robust_rl.eval.value_fit``)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise UserError("rollout_data needs at least one episode seed")
    envs = _make_envs(env_id, int(min(len(seeds), n_envs or 16)), snapshot, None, victim)
    try:
        victim.check_env(envs[0], env_id)
        res = _run(victim, env_id, attack, envs, seeds, seed=0, deterministic=deterministic, max_steps=max_steps,
                   trace="obs", progress=False, agent_name=agent_name)
    finally:
        for env in envs:
            env.close()
    rows: list[list[dict]] = [[] for _ in seeds]
    for row in res.traces:
        rows[row["episode"]].append(row)
    out = []
    for record, ep in zip(res.records, rows):
        out.append({"seed": record["seed"], "obs": np.stack([r["obs"] for r in ep]),
                    "rewards": np.array([r["reward"] for r in ep], dtype=np.float64),
                    "terminated": record["terminated"], "return": record["return"]})
    return out


def _run(victim, env_id, attack, envs, seeds, *, seed, deterministic, max_steps, trace, progress, agent_name):
    from robust_rl.envs.virtual import EnvListSims

    n, episodes = len(envs), len(seeds)
    space = envs[0].action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    d = int(np.prod(space.shape))
    torch.manual_seed(int(seed))  # stochastic nominal actions (SB3 samples from torch's global RNG)
    horizon = getattr(attack, "horizon", 1) if attack is not None else 1
    ps = getattr(attack, "spatial_p", 2.0) if attack is not None else 2.0
    pt = getattr(attack, "temporal_p", 1.0) if attack is not None else 1.0
    acc = _Accumulators(n, d, horizon, ps, pt, getattr(attack, "start_step", 0) if attack is not None else 0)
    name = agent_name or getattr(victim, "name", "agent")
    sims = EnvListSims(envs) if attack is not None and attack.needs_simulators else None
    if attack is not None:
        attack.reset(n, space)
        attack.deterministic = deterministic
    slot_episode = np.full(n, -1)
    obs = [None] * n
    next_episode = 0
    records, traces = [None] * episodes, []
    bar = _progress(progress, episodes)
    t0 = time.perf_counter()
    steps = 0

    def start(slot):
        nonlocal next_episode
        if next_episode >= episodes:
            slot_episode[slot] = -1
            return
        ep = next_episode
        next_episode += 1
        slot_episode[slot] = ep
        obs[slot], _ = envs[slot].reset(seed=seeds[ep])
        acc.clear([slot])
        if attack is not None:
            attack.episode_start(np.array([slot]))

    for slot in range(n):
        start(slot)
    done_count = 0
    while (slot_episode >= 0).any():
        slots = np.nonzero(slot_episode >= 0)[0]
        batch_obs = np.stack([obs[s] for s in slots])
        actions = victim.act(batch_obs, deterministic=deterministic)
        # every episode loop of an evaluation (clean, every attack, the value fit's rollouts) passes here
        check_actions(actions, name, lambda i, slots=slots: (acc.length[slots[i]], seeds[slot_episode[slots[i]]]))
        if attack is not None:
            delta = attack.perturb(victim, batch_obs, actions, rows=slots, sims=sims)
        else:
            delta = np.zeros_like(actions)
        executed = apply(actions, delta, low, high)
        results = _step_all(envs, slots, executed.astype(space.dtype))
        rewards = np.array([r[1] for r in results])
        acc.add(slots, rewards, delta, executed - actions)
        steps += len(slots)
        if trace:
            for i, s in enumerate(slots):
                row = {"episode": int(slot_episode[s]), "t": int(acc.length[s] - 1), "reward": float(rewards[i]),
                       "delta": delta[i].tolist(), "executed_delta": (executed[i] - actions[i]).tolist()}
                if trace == "obs":  # (internal: rollout_data) the observation the action was taken in
                    row["obs"] = batch_obs[i]
                traces.append(row)
        for i, s in enumerate(slots):
            o, _r, terminated, truncated, _info = results[i]
            obs[s] = o
            capped = max_steps is not None and acc.length[s] >= max_steps
            if terminated or truncated or capped:
                ep = int(slot_episode[s])
                records[ep] = {
                    "episode": ep, "seed": seeds[ep], "return": float(acc.ret[s]), "length": int(acc.length[s]),
                    "terminated": bool(terminated), "spent_l1": float(acc.l1[s]),
                    "spent_l2": float(np.sqrt(acc.l2sq[s])), "max_window_norm": float(acc.window_max[s]),
                    "clip_loss": float(acc.clip[s]), "mass": acc.mass[s].tolist(),
                }
                done_count += 1
                bar(done_count, episodes)
                start(s)
    wall = time.perf_counter() - t0
    config = {"env_id": env_id, "agent": name,
              "algo": getattr(victim, "algo", None), "episodes": episodes, "seed": seed,
              "deterministic": deterministic, "n_envs": n, "max_steps": max_steps,
              "surrogate": getattr(victim, "surrogate_kind", None),
              "attack": attack.config() if attack is not None else {"attack": "none"},
              "budget_units": ("relative" if getattr(attack, "relative", False) else "absolute"),
              "wall_s": round(wall, 3), "env_steps": steps,
              "virtual_steps": int(getattr(attack, "virtual_steps", 0))}
    return EvalResult(records=records, config=config, traces=traces)


def _progress(progress, total):
    if callable(progress):
        return progress
    if not progress:
        return lambda done, total: None
    from tqdm.auto import tqdm

    bar = tqdm(total=total, unit="ep", desc="episodes", leave=False, mininterval=1.0)

    def update(done, _total):
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return update
