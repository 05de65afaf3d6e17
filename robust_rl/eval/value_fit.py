"""A value function fitted on the victim's own rollouts: the planning attack's bootstrap from actions alone.

``fit_value(victim, env_id, attacks=[...])`` runs ``episodes`` episodes of the victim under each attack (None: no
attack) through ``evaluate``'s own loop (so its checks hold), on fit seeds from a stream of their own
(``SeedSequence([fit_seed, 0x7A1E])``, checked disjoint from the first 1000 evaluation seeds of ``eval_seed``), and
regresses the return-to-go

    G_t = Σ_{k ≥ t} γ^{k−t} r_k      (the episode's rewards as run: nothing after its end or its time limit)

on the observation s_t and the fraction of the time limit left, (T − t) / T. Inputs are standardised on the fit
data and clipped to ±``CLIP`` standard deviations, so V stays bounded on states the fit never saw. Two regressors,
both seeded: ``method="mlp"`` (default; 2 × 64 tanh, full-batch Adam, at most ``MAX_SAMPLES`` evenly spaced samples)
and ``method="ridge"`` (ridge regression on random Fourier features plus the inputs).

Everything it reads is what the policy did: the rewards and states its actions produced. A submission's own
critic, discount or reward scale never enters, so submissions that act alike get the same V (protocol 4,
``robust_rl.leaderboard.protocol``). Which rollouts: on zoo PPO Hopper a V fitted on clean rollouts left the planner
blind (every candidate ends off the clean trajectory, where such a V extrapolates: 3428 at B = 0.5 against 364
with the agent's critic), while one fitted under the universal pattern at 0.5, 1, 1.5 and 2 × B
(``scaled_universals``) matched the critic (Hopper 368 vs 364 at B = 0.5, 504 vs 491 at 0.25) and beat it on
LunarLander (−5.5 vs 92.1 at B = 1); benchmarks/results/plan_value.json.

The result is a ``FittedValue``: ``V(obs (n, *obs_shape), steps (n,)) -> (n,)`` in env reward units, with its
``gamma`` (the discount of its targets, which the planner uses for its rollouts too) and ``config()``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robust_rl.attacks.base import check_budget, check_positive_int
from robust_rl.errors import UserError

SEED_TAG = 0x7A1E
CLIP = 5.0
MAX_SAMPLES = 4096
METHODS = ("mlp", "ridge")


def value_seed_list(fit_seed: int, n: int) -> list[int]:
    """The value fit's episode seeds: a stream of their own (``episode_seeds`` uses SeedSequence(seed))."""
    states = np.random.SeedSequence([int(fit_seed), SEED_TAG]).generate_state(int(n), dtype=np.uint32)
    return [int(s % (2**31 - 1)) for s in states]


def scaled_universals(universal, scales: Sequence[float]) -> list:
    """The universal attack's pattern at ``scale × B`` for each scale (the same windows, norms and units)."""
    from robust_rl.attacks import make_attack

    return [make_attack("universal", budget=float(s) * universal.budget, horizon=universal.horizon,
                        spatial=universal.spatial_p, temporal=universal.temporal_p, pattern=universal.unit,
                        relative=universal.relative, start_step=universal.start_step) for s in scales]


@dataclass
class FittedValue:
    """V(s, t) = f(z) + mean(G), z = clip((x − mean) / std, ±CLIP), x = (s, (T − t) / T); see the module docstring.
    ``layers``: the MLP's (weight, bias) pairs (tanh between them), or one linear map of ridge's features."""

    mean: np.ndarray
    std: np.ndarray
    layers: list[tuple[np.ndarray, np.ndarray]]
    target_mean: float
    gamma: float
    limit: int | None  # the episode's time limit T (None: none; then the time input is 0)
    rff: tuple[np.ndarray, np.ndarray] | None = None  # ridge: (projections (p, D), phases (D,))
    info: dict[str, Any] = field(default_factory=dict)

    def inputs(self, obs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """z: the standardised, clipped (observation, time left) rows."""
        return np.clip((_raw_inputs(obs, steps, self.limit) - self.mean) / self.std, -CLIP, CLIP)

    def __call__(self, obs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        h = self.inputs(obs, steps)
        if self.rff is not None:
            h = _rff(h, *self.rff)
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        return h[:, 0] + self.target_mean

    def config(self) -> dict[str, Any]:
        return {"kind": "fitted", "gamma": self.gamma, **self.info}


def fit_value(victim, env_id: str, *, attacks: Sequence = (None,), episodes: int = 2, gamma: float = 1.0,
              fit_seed: int = 0, eval_seed: int = 0, method: str = "mlp", max_steps: int | None = None,
              hidden: int = 64, iterations: int = 1000, features: int = 256, ridge: float = 1e-3) -> FittedValue:
    """Fit V on ``episodes`` rollouts of ``victim`` per entry of ``attacks`` (None = unattacked), on fit seeds; see
    the module docstring. mlp: ``hidden`` units per layer, ``iterations`` Adam steps; ridge: ``features`` random
    features, ``ridge`` the penalty per sample on the standardised target. Seeded by ``fit_seed``."""
    from robust_rl.eval.evaluate import rollout_data
    from robust_rl.eval.universal_fit import check_disjoint

    gamma = check_budget(gamma, "gamma")
    if gamma > 1:
        raise UserError(f"gamma must be in [0, 1], got {gamma}")
    if method not in METHODS:
        raise UserError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    episodes = check_positive_int(episodes, "episodes")
    attacks = list(attacks)
    if not attacks:
        raise UserError("fit_value needs at least one entry in attacks (None: the unattacked victim)")
    seeds = value_seed_list(fit_seed, episodes * len(attacks))
    check_disjoint(seeds, eval_seed)
    data = []
    for i, attack in enumerate(attacks):
        data += rollout_data(victim, env_id, seeds[i * episodes:(i + 1) * episodes], attack, max_steps=max_steps)
    obs = np.concatenate([ep["obs"].reshape(len(ep["rewards"]), -1) for ep in data])
    steps = np.concatenate([np.arange(len(ep["rewards"])) for ep in data])
    G = np.concatenate([_returns_to_go(ep["rewards"], gamma) for ep in data])
    limit = _time_limit(victim, env_id)
    value = FittedValue(mean=np.zeros(obs.shape[1] + 1), std=np.ones(obs.shape[1] + 1), layers=[],
                        target_mean=float(G.mean()), gamma=gamma, limit=limit)
    x = _raw_inputs(obs, steps, limit)
    value.mean = x.mean(axis=0)
    std = x.std(axis=0)
    value.std = np.where(std > 1e-8, std, 1.0)  # a constant input (a contact flag never set) stays constant
    z = value.inputs(obs, steps)
    y = G - value.target_mean
    rng = np.random.default_rng([int(fit_seed), SEED_TAG, 1])
    if method == "mlp":
        keep = np.unique(np.linspace(0, len(y) - 1, min(len(y), MAX_SAMPLES)).round().astype(np.int64))
        value.layers = _fit_mlp(z[keep], y[keep], seed=int(fit_seed), hidden=check_positive_int(hidden, "hidden"),
                                steps=check_positive_int(iterations, "iterations"))
    else:
        features = check_positive_int(features, "features")
        omega = rng.standard_normal((z.shape[1], features)) / np.sqrt(z.shape[1])
        value.rff = (omega, rng.uniform(0.0, 2 * np.pi, features))
        phi = _rff(z, *value.rff)
        scale = float(y.std()) or 1.0
        A = phi.T @ phi + check_budget(ridge, "ridge") * len(y) * np.eye(phi.shape[1])
        value.layers = [((np.linalg.solve(A, phi.T @ (y / scale)) * scale)[:, None], np.zeros(1))]
    resid = value(obs, steps) - G
    value.info = {"method": method, "episodes": episodes, "fit_seed": int(fit_seed), "fit_seeds": seeds,
                  "attacks": [None if a is None else {"attack": a.name, "budget": float(a.budget)} for a in attacks],
                  "samples": int(len(G)), "limit": limit, "fit_rmse": float(np.sqrt(np.mean(resid**2))),
                  "target_std": float(G.std()), "returns": [float(ep["return"]) for ep in data]}
    return value


def _returns_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out = np.zeros(len(rewards))
    acc = 0.0
    for k in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[k]) + gamma * acc
        out[k] = acc
    return out


def _raw_inputs(obs, steps, limit) -> np.ndarray:
    """x = (the flattened observation, the fraction of the time limit left)."""
    obs = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
    steps = np.asarray(steps, dtype=np.float64).reshape(-1)
    left = np.zeros_like(steps) if limit is None else np.maximum(limit - steps, 0.0) / limit
    return np.concatenate([obs, left[:, None]], axis=1)


def _rff(z: np.ndarray, omega: np.ndarray, phase: np.ndarray) -> np.ndarray:
    return np.concatenate([np.ones((len(z), 1)), z, np.sqrt(2.0 / omega.shape[1]) * np.cos(z @ omega + phase)], axis=1)


def _fit_mlp(z, y, *, seed: int, hidden: int, steps: int, lr: float = 3e-3, weight_decay: float = 1e-4):
    """(weight, bias) pairs of a 2-hidden-layer tanh MLP fitted to y by full-batch Adam (seeded, torch's global RNG
    left as it was)."""
    import torch

    scale = float(y.std()) or 1.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = torch.nn.Sequential(torch.nn.Linear(z.shape[1], hidden), torch.nn.Tanh(),
                                  torch.nn.Linear(hidden, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1))
        opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
        X = torch.as_tensor(z, dtype=torch.float32)
        Y = torch.as_tensor(y / scale, dtype=torch.float32)[:, None]
        for _ in range(steps):
            opt.zero_grad()
            loss = ((net(X) - Y) ** 2).mean()
            loss.backward()
            opt.step()
    layers = [(m.weight.detach().numpy().astype(np.float64).T.copy(), m.bias.detach().numpy().astype(np.float64))
              for m in net if isinstance(m, torch.nn.Linear)]
    w, b = layers[-1]
    layers[-1] = (w * scale, b * scale)
    return layers


def _time_limit(victim, env_id: str) -> int | None:
    import gymnasium as gym

    kwargs = getattr(victim, "env_kwargs", None) or {}
    limit = kwargs.get("max_episode_steps", gym.spec(env_id).max_episode_steps)
    return None if limit is None else int(limit)
