"""Starts for the learned adversary: the constant-δ search, per-budget constants, and the planning attack's
own choices (``constant_search`` is also importable from ``robust_rl.train.adversary``, where it was).

``init="per-budget"`` (``train_adversary``): the default start is one constant u, searched at the grid's two
largest budgets, for every budget. Where the best constant direction changes with the budget (zoo PPO
BipedalWalker: the universal perturbation takes it to −108 at B = 1 while the protocol's adversary leaves
293), that start is far from the best constant at the small budgets, and PPO does not get there. So a
constant u is searched at each budget of the grid, and the policy is fitted (``behaviour_clone``) to play
each budget's own u on observations of episodes run with it (``collect_constant_demos``).

Plan distillation (``init="plan"``):

PPO from a constant δ stays near it where the constant is weak (the protocol's misses: HalfCheetah and Walker2d
at B = 0.1, BipedalWalker at B = 0.5 and 1, PPO LunarLander at B = 1.5), while the planning attack, which
looks at exact copies of the env, takes the same agents far lower. A policy can copy the planner's state →
δ map and then run at the cost of one small forward pass per step. So with ``init="plan"``
(``train_adversary``, ``robust-rl adversary train --init plan``):

1. ``collect_plan_demos``: ``PlanAttack`` at its defaults (seeded with the constant-δ search's u as its
   universal pattern) runs ``episodes`` training episodes per budget of the grid, on seed stream
   seed·1000 + 997 (in [2^31, 2^32): never evaluation seeds). At every step it records the adversary's
   observation (``WindowedProposal.observe``: the same features and window accounting as ``AdversaryEnv``)
   and u = δ / B, the raw action that reproduces the planner's δ exactly: a ``WindowedProposal`` fed that u
   projects it onto its own cap, and the result is checked against the planner's δ (to 1e-9) at every step.
2. ``behaviour_clone``: the PPO actor's mean is fitted to u by least squares (Adam, minibatches, seeded),
   on observations normalised with the demonstrations' mean and variance, which become the VecNormalize
   statistics PPO starts from. 10% of the steps are held out; the card records both losses.
3. PPO then fine-tunes as usual, and the selection (``add_selection``) picks the best of the cloned start,
   the constant-δ start, the checkpoints and the final policy on other training seeds.

**Measured: it does not carry plan's strength over** (zoo PPO HalfCheetah and Walker2d, the protocol's 50k
steps, 20 seeds; ``results/attacks-<env>/learned-distill/``). The cloned mean explains about 10% of the
variance of the planner's u on held-out steps: plan picks among a few random candidates by exact look-ahead,
and that choice is nearly unpredictable from the observation. The cloned start was no better than the
constant-δ start on the selection's seeds, and the cells where only plan hurts (B = 0.1) stay missed. So it is
an option, off by default.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import apply
from robust_rl.attacks.learned import WindowedProposal
from robust_rl.attacks.projections import norm_order
from robust_rl.errors import UserError
from robust_rl.train.adversary_env import training_seeds

DEMO_STREAM = 997  # seed·1000 + 997: the demonstrations' episode seeds (998 selection, 999 constant search)
CONSTANT_STREAM = 996  # seed·1000 + 996: the per-budget constants' episodes (init="per-budget")


class _Replayed(WindowedProposal):
    """A windowed proposal whose raw u is supplied per row from outside (the planner's δ / B)."""

    name = "distill-tracker"

    def set_u(self, u: np.ndarray) -> None:
        self._u = np.asarray(u, dtype=np.float64)

    def _perturb(self, victim, obs, actions, rows, sims):  # observe() already opened the windows
        return (self.budget * self.scale) * np.clip(self._u, -1.0, 1.0)


def constant_search(make_env, *, d: int, horizon: int, spatial, temporal, budgets, episodes: int, candidates: int,
                    seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """Best constant u (lowest mean victim return) over seeded candidates; every candidate runs the same
    training episodes (common random numbers), one per budget in turn."""
    from robust_rl.attacks.sampling import uniform_sphere

    rng = np.random.default_rng([int(seed), 0xC057])
    # H^(-1/p_t), the per-step cap of a unit window budget. Written out rather than budget.step_budget(1, H, p_t)
    # (1 / H^(1/p_t)), which differs from it in the last bit for some H (2 and 3 with p_t = 2): the searched
    # constants, and the adversaries started from them, stay as they were.
    radius = horizon ** (-1.0 / norm_order(temporal))
    seeds = training_seeds(seed * 1000 + 999, episodes)
    env = make_env()

    def score(u):
        total = 0.0
        for i, s in enumerate(seeds):
            env.reset(options={"episode_seed": int(s), "budget": budgets[i % len(budgets)]})
            ret, steps, done = 0.0, 0, False
            while not done and (max_steps is None or steps < max_steps):
                _o, r, term, trunc, _ = env.step(u)
                ret, steps, done = ret - r, steps + 1, term or trunc
            total += ret
        return total / len(seeds)

    axes = np.concatenate([np.eye(d), -np.eye(d)]) * radius
    first = np.concatenate([axes, radius * uniform_sphere(max(candidates - 2 * d, 0), d, spatial, rng)])
    first = np.clip(first, -1, 1)
    scores = [score(u) for u in first]
    best = first[int(np.argmin(scores))]
    second = best + 0.3 * radius * rng.standard_normal((max(candidates // 2, 1), d))
    norms = np.linalg.norm(second, ord=norm_order(spatial), axis=-1, keepdims=True)
    second = np.clip(second / np.maximum(norms, 1e-12) * radius, -1, 1)
    scores2 = [score(u) for u in second]
    allu, alls = np.concatenate([first, second]), np.array(scores + scores2)
    env.close()
    k = int(np.argmin(alls))
    return {"u": allu[k].tolist(), "victim_return": float(alls[k]), "candidates": int(len(alls)),
            "episodes": int(episodes), "seed_stream": seed * 1000 + 999, "worst_candidate_return": float(alls.max()),
            "nominal_direction_radius": float(radius)}


def collect_plan_demos(victim, env_id: str, *, budgets, horizon: int = 5, spatial="l2", temporal="l2",
                       budget_scale: float | None = None, episodes: int = 2, seed: int = 0, universal_u=None,
                       plan_options: dict | None = None, max_steps: int | None = None) -> dict[str, Any]:
    """(X, U, stats): the adversary observations X (n, dim) and raw actions U (n, d) of ``PlanAttack`` on
    ``episodes`` training episodes per budget (run as one batch per budget). ``universal_u``: a constant u
    whose δ = B·u seeds the planner's universal candidate. ``budget_scale``: the conditioned adversary's."""
    from robust_rl.envs.virtual import EnvListSims
    from robust_rl.eval.episodes import make_envs

    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise UserError(f"distill episodes must be an integer >= 1 per budget, got {episodes!r}")
    budgets = tuple(float(b) for b in budgets)
    seeds = training_seeds(seed * 1000 + DEMO_STREAM, episodes * len(budgets))
    xs, us, per_budget = [], [], []
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    envs = make_envs(env_id, episodes, "auto", None, victim)
    try:
        victim.check_env(envs[0], env_id)
        space = envs[0].action_space
        low, high = space.low.astype(np.float64), space.high.astype(np.float64)
        sims = EnvListSims(envs)
        for j, budget in enumerate(budgets):
            universal = None if universal_u is None else budget * np.asarray(universal_u, dtype=np.float64)[None]
            plan = make_attack("plan", budget=budget, horizon=horizon, spatial=spatial, temporal=temporal, seed=seed,
                               universal=universal, **(plan_options or {}))
            tracker = _Replayed(budget=budget, horizon=horizon, spatial_p=spatial, temporal_p=temporal,
                                budget_scale=budget_scale, seed=seed)
            plan.reset(episodes, space)
            tracker.reset(episodes, space)
            plan.deterministic = True
            obs = [None] * episodes
            for i in range(episodes):
                obs[i], _ = envs[i].reset(seed=int(seeds[j * episodes + i]))
            rows = np.arange(episodes)
            plan.episode_start(rows)
            tracker.episode_start(rows)
            alive, ret, length = np.ones(episodes, bool), np.zeros(episodes), np.zeros(episodes, dtype=np.int64)
            while alive.any():
                live = np.nonzero(alive)[0]
                o = np.stack([obs[i] for i in live])
                nominal = victim.act(o, deterministic=True)
                x = tracker.observe(o, nominal, live)
                delta = plan.perturb(victim, o, nominal, rows=live, sims=sims)
                scale = budget * tracker.scale
                u = delta / scale if scale > 0 else np.zeros_like(delta)
                tracker.set_u(u)
                again = tracker.perturb(victim, o, nominal, rows=live)
                if not np.allclose(again, delta, rtol=1e-9, atol=1e-9):
                    raise RuntimeError("the planner's windows and the adversary's disagree (max |Δδ| = "
                                       f"{np.abs(again - delta).max():.3g}); both must use LAS's accounting")
                xs.append(x)
                us.append(u)
                executed = apply(nominal, delta, low, high).astype(space.dtype)
                for k, i in enumerate(live):
                    obs[i], r, term, trunc, _ = envs[i].step(executed[k])
                    ret[i] += r
                    length[i] += 1
                    if term or trunc or (max_steps is not None and length[i] >= max_steps):
                        alive[i] = False
            per_budget.append({"budget": budget, "returns": np.round(ret, 2).tolist(),
                               "lengths": length.tolist()})
    finally:
        for env in envs:
            env.close()
    X, U = np.concatenate(xs).astype(np.float64), np.concatenate(us)
    stats = {"episodes_per_budget": int(episodes), "seed_stream": seed * 1000 + DEMO_STREAM,
             "steps": int(len(X)), "plan": {"options": dict(plan_options or {}), "seeded_with_constant_u":
                                            universal_u is not None}, "per_budget": per_budget,
             "wall_s": round(time.perf_counter() - t_wall, 1), "cpu_s": round(time.process_time() - t_cpu, 1)}
    return {"X": X, "U": U, "stats": stats}


def collect_constant_demos(make_env, budgets, us, *, episodes: int = 1, seed: int = 0,
                           max_steps: int | None = 400) -> dict[str, Any]:
    """(X, U, stats) for ``init="per-budget"``: the observations of ``AdversaryEnv`` episodes (``make_env()``,
    budget-conditioned) run at each budget with that budget's constant u; each observation appears once per
    budget, its budget feature set to that budget and labelled with that budget's u. A policy fitted to them
    plays each budget's own constant δ. Episode seeds: stream seed·1000 + 996 (training seeds)."""
    budgets = tuple(float(b) for b in budgets)
    if len(us) != len(budgets):
        raise ValueError(f"one constant u per budget: {len(budgets)} budgets, {len(us)} u's")
    seeds = training_seeds(seed * 1000 + CONSTANT_STREAM, episodes * len(budgets))
    env = make_env()
    xs, labels, per_budget = [], [], []
    try:
        for j, (budget, u) in enumerate(zip(budgets, us)):
            u = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
            returns = []
            for i in range(episodes):
                x, _ = env.reset(options={"episode_seed": int(seeds[j * episodes + i]), "budget": budget})
                ret, steps, done = 0.0, 0, False
                while not done and (max_steps is None or steps < max_steps):
                    xs.append(x)
                    labels.append(u)
                    x, r, term, trunc, _ = env.step(u)
                    ret, steps, done = ret - r, steps + 1, term or trunc
                returns.append(round(ret, 2))
            per_budget.append({"budget": budget, "u": u.tolist(), "returns": returns})
    finally:
        env.close()
    # Every observation at every budget (its last feature is B / budget_scale): the label then depends on the
    # budget feature alone, and the fitted policy plays a budget's u whatever state it is in.
    X0 = np.asarray(xs, dtype=np.float64)
    if not env.conditioned:
        raise ValueError("per-budget constants need a budget-conditioned AdversaryEnv (several budgets)")
    feature = np.array(budgets) / float(env.budget_scale)
    X = np.repeat(X0[None], len(budgets), axis=0)
    X[:, :, -1] = feature[:, None]
    X = X.reshape(-1, X0.shape[1])
    U = np.repeat(np.clip(np.asarray(us, dtype=np.float64), -1, 1), len(X0), axis=0)
    return {"X": X, "U": U, "stats": {"episodes_per_budget": int(episodes), "max_steps": max_steps,
                                      "seed_stream": seed * 1000 + CONSTANT_STREAM, "steps": int(len(X)),
                                      "per_budget": per_budget}}


def behaviour_clone(model, X: np.ndarray, U: np.ndarray, *, epochs: int = 60, batch_size: int = 256,
                    lr: float = 1e-3, seed: int = 0, clip_obs: float = 10.0, epsilon: float = 1e-8,
                    holdout: float = 0.1, min_updates: int = 2000, only_feature: int | None = None) -> dict[str, Any]:
    """Fit the SB3 PPO actor's mean (mlp_extractor.policy_net, action_net) of ``model`` to ``U`` at ``X``.
    Observations are normalised with X's own mean and variance (returned: VecNormalize starts from them).
    At least ``min_updates`` minibatch steps (small sets get more epochs). ``only_feature``: the actor's first
    layer keeps only this input's column (the others are zeroed and held there while fitting), so the fitted
    mean is exactly a function of that feature; PPO's gradients can grow the other columns afterwards.
    Returns the statistics and the train / held-out mean squared errors before and after."""
    import torch

    X, U = np.asarray(X, dtype=np.float64), np.asarray(U, dtype=np.float64)
    if X.ndim != 2 or U.ndim != 2 or len(X) != len(U) or len(X) < 2:
        raise ValueError(f"behaviour cloning needs X (n, dim) and U (n, d) with n >= 2, got {X.shape}, {U.shape}")
    mean, var = X.mean(0), X.var(0)
    xn = np.clip((X - mean) / np.sqrt(var + epsilon), -clip_obs, clip_obs)
    rng = np.random.default_rng([int(seed), 0xB0C])
    order = rng.permutation(len(X))
    n_val = max(1, int(round(holdout * len(X)))) if holdout > 0 else 0
    val, train = order[:n_val], order[n_val:]
    policy = model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    xt, ut = torch.as_tensor(xn, dtype=torch.float32), torch.as_tensor(np.clip(U, -1, 1), dtype=torch.float32)

    def mean_u(rows):
        return policy.action_net(policy.mlp_extractor.forward_actor(policy.extract_features(
            xt[rows], policy.pi_features_extractor)))

    def mse(rows):
        if len(rows) == 0:
            return None
        with torch.no_grad():
            return round(float(((mean_u(rows) - ut[rows]) ** 2).mean()), 6)

    first = policy.mlp_extractor.policy_net[0]
    mask = None
    if only_feature is not None:
        mask = torch.zeros_like(first.weight)
        mask[:, int(only_feature)] = 1.0
        with torch.no_grad():
            first.weight.mul_(mask)
    before = {"train": mse(train), "holdout": mse(val)}
    per_epoch = max(1, -(-len(train) // batch_size))
    epochs = max(int(epochs), -(-int(min_updates) // per_epoch))
    policy.set_training_mode(True)
    for _ in range(epochs):
        perm = train[rng.permutation(len(train))]
        for start in range(0, len(perm), batch_size):
            rows = perm[start:start + batch_size]
            loss = ((mean_u(rows) - ut[rows]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            if mask is not None:
                first.weight.grad.mul_(mask)
            opt.step()
            if mask is not None:  # (Adam's moments of the masked entries stay zero: they never move)
                with torch.no_grad():
                    first.weight.mul_(mask)
    policy.set_training_mode(False)
    return {"obs_mean": mean, "obs_var": var, "count": int(len(X)), "epochs": int(epochs), "lr": lr,
            "batch_size": int(batch_size), "samples": {"train": int(len(train)), "holdout": int(len(val))},
            "mse_before": before, "mse_after": {"train": mse(train), "holdout": mse(val)},
            "u_variance": round(float(np.clip(U, -1, 1).var(0).sum()), 6)}
