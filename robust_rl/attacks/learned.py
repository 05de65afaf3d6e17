"""The learned δ-adversary (NR-MDP / SA-MDP): a trained PPO policy proposes δ, the ``Attack`` base projects it.

The attacker's MDP (docs/attacks.md, "Learned"; trained by ``robust_rl.train.adversary``):

- **Observation** (``adversary_observation``, shared with ``robust_rl.train.adversary_env.AdversaryEnv`` so
  training and attack build it the same way): the raw env observation, the victim's nominal action (env
  units), the fraction of the window budget left (B_rem / B), the steps left in the window (h / H), and, for a
  budget-conditioned adversary, the window budget itself (B / budget_scale).
- **Action**: a raw u ∈ [-1, 1]^d. δ = P_cap(B·u): u is scaled by the window budget B (per-step mode: b) and
  projected onto the current cap — LAS's remaining window budget under the same ℓ_{p_t} accounting
  (windowed, the default) or the per-step ℓ_{p_s} ball of radius b (``per_step=True``). A constant u with
  ‖u‖_{p_s} = H^{-1/p_t} is the constant δ that fits every window (the universal perturbation's shape); larger
  u spends the window faster, up to all of it in one step.
- The projection, the charge and the finiteness check are the ``Attack`` base's (``perturb`` is final), so
  every window's ℓ_{p_t} norm of per-step ℓ_{p_s} norms stays ≤ B whatever the policy outputs.

The policy runs as a numpy forward pass over the weights of SB3's MlpPolicy actor (read from the saved
``policy.pth`` with ``torch.load(weights_only=True)``: nothing is unpickled), deterministic (the mean, clipped
to [-1, 1]) by default. Its input is normalised with the VecNormalize statistics of its own training
(``obs_norm.npz`` beside ``adversary.zip``). For alternation (ATLA) pass an in-memory SB3 model instead of a
path: its weights are read as views of the live parameters, so updates in place are seen without a reload.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robust_rl.attacks.base import Attack, check_positive_int
from robust_rl.attacks.projections import _any, _max, _sum, norm_name, norm_order
from robust_rl.errors import UserError, short

try:  # what np.clip(x, lo, hi) calls for float arrays, minus its Python-level wrappers (per-step hot path)
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - another numpy layout
    _clip = np.clip

CARD_KIND = "robust_rl.learned_adversary"
OBS_FEATURES = ("env_obs", "nominal_action", "window_budget_left_frac", "window_steps_left_frac")


def adversary_observation(obs: np.ndarray, nominal: np.ndarray, budget_left: np.ndarray, steps_left: np.ndarray,
                          budget: np.ndarray | float | None = None) -> np.ndarray:
    """The adversary's observation rows (m, obs_dim + d + 2 [+ 1]), float32.

    obs (m, ...) raw env observations; nominal (m, d) the victim's nominal actions (env units); budget_left
    (m,) B_rem / B; steps_left (m,) h / H; budget: B / budget_scale (budget-conditioned adversaries only)."""
    obs = np.asarray(obs)
    m = obs.shape[0]
    o, a = obs.reshape(m, -1), np.asarray(nominal).reshape(m, -1)
    i, k = o.shape[1], o.shape[1] + a.shape[1]
    x = np.empty((m, k + 2 + (budget is not None)), dtype=np.float32)
    x[:, :i], x[:, i:k], x[:, k], x[:, k + 1] = o, a, budget_left, steps_left
    if budget is not None:
        x[:, k + 2] = budget
    return x


class WindowedProposal(Attack):
    """An attack whose proposal is δ = B·u for a raw u ∈ [-1, 1]^d, held to a window budget (or a per-step cap).

    Windows as LAS: B_rem = B and h = H at the episode start and every H steps after; after each step
    p_t = 1: B_rem −= u, p_t = 2: B_rem = sqrt(B_rem² − u²), with u = ‖δ‖_{p_s} of the projected δ.
    Subclasses implement ``_raw(x, rows) -> u`` from the adversary observation rows ``x``.
    ``budget_scale``: divide B by this in the observation (budget-conditioned adversaries); None: no budget
    feature."""

    def __init__(self, *, budget: float, horizon: int = 5, spatial_p=2, temporal_p=2, per_step: bool = False,
                 budget_scale: float | None = None, relative: bool = False, start_step: int = 0,
                 seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        self.horizon = check_positive_int(horizon, "horizon")
        self.temporal_p = norm_order(temporal_p)
        if self.temporal_p not in (1.0, 2.0):
            raise UserError(f"temporal norm must be l1 or l2, got {temporal_p!r}")
        self.per_step = bool(per_step)
        if per_step:
            self.horizon = 1  # every step is its own window: the cap is b
        self.budget_scale = None if budget_scale is None else float(budget_scale)

    # -- windows (LAS's accounting) --------------------------------------------------------------------------
    def _on_reset(self) -> None:
        self.remaining = np.zeros(self.n_envs)
        self.h = np.zeros(self.n_envs, dtype=np.int64)

    def _on_episode_start(self, rows: np.ndarray) -> None:
        self.remaining[rows] = self.budget * self.scale
        self.h[rows] = self.horizon

    def _refresh_windows(self, rows: np.ndarray, h: np.ndarray | None = None) -> bool:
        """Open a fresh window on the rows whose window is spent (``h``: ``self.h[rows]`` if at hand).
        Returns whether any did."""
        spent = (self.h[rows] if h is None else h) <= 0
        if not _any(spent, axis=None):
            return False
        fresh = rows[spent]
        self.remaining[fresh] = self.budget * self.scale
        self.h[fresh] = self.horizon
        return True

    def _cap(self, rows: np.ndarray) -> np.ndarray:
        return self.remaining[rows]

    def _charge(self, rows: np.ndarray, delta: np.ndarray) -> None:
        p = self.spatial_p
        if rows.size == 1 and p == 2.0 and delta.shape[-1]:  # one episode: the same IEEE ops on Python floats
            r, u = rows[0], math.sqrt(_sum(delta * delta, axis=-1).item())
            rem = float(self.remaining[r])
            self.remaining[r] = max(0.0, rem - u) if self.temporal_p == 1.0 else math.sqrt(max(0.0, rem * rem - u * u))
            self.h[r] -= 1
            return
        u = np.sqrt(_sum(delta * delta, axis=-1)) if p == 2.0 else _sum(np.abs(delta), axis=-1) if p == 1.0 \
            else _max(np.abs(delta), axis=-1)
        if self.temporal_p == 1.0:
            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)
        else:
            self.remaining[rows] = np.sqrt(np.maximum(0.0, self.remaining[rows] ** 2 - u**2))
        self.h[rows] -= 1

    # -- observation and proposal ------------------------------------------------------------------------------
    def observe(self, obs: np.ndarray, actions: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The adversary's observation of ``rows`` now (opens a fresh window where the last one is spent)."""
        rows = np.asarray(rows, dtype=np.int64)
        h = self.h[rows]
        if self._refresh_windows(rows, h):
            h = self.h[rows]
        full = self.budget * self.scale
        left = self.remaining[rows] / full if full > 0 else np.zeros(rows.size)
        steps = h / self.horizon
        budget = None if self.budget_scale is None else self.budget / self.budget_scale
        return adversary_observation(obs, actions, left, steps, budget)

    def _perturb(self, victim, obs, actions, rows, sims):
        u = _clip(np.asarray(self._raw(self.observe(obs, actions, rows), rows), dtype=np.float64), -1.0, 1.0)
        return (self.budget * self.scale) * u  # the base projects onto the cap and charges it

    def _raw(self, x: np.ndarray, rows: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def config(self) -> dict[str, Any]:
        return {**super().config(), "horizon": self.horizon, "temporal": norm_name(self.temporal_p),
                "per_step": self.per_step}


# -- the saved adversary --------------------------------------------------------------------------------------------
_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


def _actor_layers(state: dict[str, Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) of the actor MLP (mlp_extractor.policy_net.* then action_net) from an SB3 state dict."""
    prefix = "mlp_extractor.policy_net."
    idx = sorted({int(k[len(prefix):].split(".")[0]) for k in state if k.startswith(prefix) and k.endswith(".weight")})
    names = [f"{prefix}{i}" for i in idx] + ["action_net"]
    if "action_net.weight" not in state:
        raise UserError("the adversary's weights have no 'action_net'; it must be an SB3 PPO MlpPolicy")
    layers = []
    for name in names:
        w, b = state[f"{name}.weight"], state[f"{name}.bias"]
        layers.append((w.detach().numpy().T if torch.is_tensor(w) else np.asarray(w).T,
                       b.detach().numpy() if torch.is_tensor(b) else np.asarray(b)))
    return layers


def _per_budget_choice(card: dict[str, Any] | None, budget) -> str | None:
    """The checkpoint the card's per-budget selection chose at ``budget`` (a grid budget), if it is not the
    folder's own adversary; else None."""
    sel = (card or {}).get("selection") or {}
    per = sel.get("per_budget")
    if not per:
        return None
    for key, choice in per.items():
        if math.isclose(float(key), float(budget), rel_tol=1e-9, abs_tol=1e-12):
            return None if choice["chosen"] == sel.get("chosen") else str(choice["chosen"])
    return None


def read_card(path: str | Path, *, kind: str = CARD_KIND, what: str = "learned-adversary",
              made_by: str = "`robust-rl adversary train`", hint: str = "") -> tuple[Path, dict[str, Any]]:
    """(adversary.zip path, card) for an adversary folder or its zip (the card is ``card.json`` beside it), whose card
    says ``kind`` (the δ adversary's by default; the ā adversary's reader passes its own); a one-line UserError
    naming ``what`` and ``made_by`` otherwise, ``hint`` appended when the card is of another kind."""
    path = Path(path)
    zip_path = path / "adversary.zip" if path.is_dir() else path
    if not zip_path.is_file():
        raise UserError(f"{what} {short(str(path))} not found; pass the folder written by {made_by} (with "
                        "adversary.zip and card.json) or its adversary.zip")
    card_path = zip_path.parent / "card.json"
    if not card_path.is_file():
        raise UserError(f"{what} {short(str(path))} has no card.json beside {zip_path.name}; keep the folder "
                        f"written by {made_by} together")
    try:
        card = json.loads(card_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserError(f"{short(str(card_path))} is not valid JSON; re-train or restore the card") from None
    if not isinstance(card, dict) or card.get("kind") != kind:
        got = card.get("kind") if isinstance(card, dict) else card
        raise UserError(f"{short(str(card_path))} is not a {what} card (kind {short(got)}, want {kind!r}){hint}")
    return zip_path, card


def _load_state(zip_path: Path) -> dict[str, torch.Tensor]:
    try:
        with zipfile.ZipFile(zip_path) as archive:
            raw = archive.read("policy.pth")
    except (zipfile.BadZipFile, KeyError):
        raise UserError(f"{str(zip_path)!r} is not an SB3 model zip with policy.pth; re-save the adversary") from None
    return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)


def _load_obs_norm(zip_path: Path):
    path = zip_path.parent / "obs_norm.npz"
    if not path.is_file():
        return None
    with np.load(path) as z:
        return {k: z[k].astype(np.float64) for k in ("mean", "var", "epsilon", "clip_obs")}


class LearnedAttack(WindowedProposal):
    """A trained δ-adversary applied through the ``Attack`` base, batched over episodes (one numpy forward pass
    of the adversary's actor per step for all rows).

    adversary: a folder (``adversary.zip`` + ``card.json`` [+ ``obs_norm.npz``]), its zip, or an in-memory SB3
    PPO model (alternation); ``obs_norm``: for an in-memory model, its VecNormalize (read live) or a dict with
    mean, var, epsilon, clip_obs. The card must match the threat model asked for — spatial, temporal, horizon,
    per-step or windowed — and ``env_id`` when given, else ValueError. ``budget`` is the window budget B (b when
    per-step); a budget-conditioned adversary takes any B within its training grid's range, otherwise B must be
    the one it was trained for. ``deterministic=False`` samples u from the policy's Gaussian (seeded).
    A folder whose card has a per-budget selection (``train_adversary(select_per_budget=True)``) plays, at a
    budget of its grid, the checkpoint chosen for that budget (``self.checkpoint``, in ``config()``).
    """

    name = "learned"

    def __init__(self, *, adversary, budget: float, horizon: int = 5, spatial_p=2, temporal_p=2,
                 per_step: bool = False, env_id: str | None = None, obs_norm=None, deterministic: bool = True,
                 relative: bool = False, start_step: int = 0, seed: int | None = 0):
        card, state, norm, live = self._resolve(adversary, obs_norm)
        self.card = card
        self.checkpoint = _per_budget_choice(card, budget) if isinstance(adversary, (str, Path)) else None
        if self.checkpoint is not None:  # the selection's best checkpoint at this grid budget
            root = read_card(adversary)[0].parent.resolve()
            sub = (root / self.checkpoint).resolve()
            if not sub.is_relative_to(root) or sub == root:
                raise UserError(f"the card's per-budget selection names {self.checkpoint!r}, outside the adversary "
                                 "folder; re-run `robust-rl adversary select` on it")
            _, state, norm, live = self._resolve(sub, obs_norm)
        threat = card.get("threat", {}) if card else {}
        conditioned = bool(threat.get("budget_conditioned", False))
        super().__init__(budget=budget, horizon=horizon, spatial_p=spatial_p, temporal_p=temporal_p,
                         per_step=per_step, budget_scale=threat.get("budget_scale") if conditioned else None,
                         relative=relative, start_step=start_step, seed=seed)
        if card:
            self._check_card(card, env_id)
        self.source = str(adversary) if isinstance(adversary, (str, Path)) else type(adversary).__name__
        self.policy_deterministic = bool(deterministic)
        self._live_norm = live
        self._norm = norm
        # Statistics read from the adversary's folder are private copies: their divisor sqrt(var + eps) is
        # computed once (the same array every step). A dict passed in is read at every call, as before.
        self._norm_std = np.sqrt(norm["var"] + norm["epsilon"]) \
            if norm is not None and isinstance(adversary, (str, Path)) else None
        self._layers = _actor_layers(state)
        if isinstance(adversary, (str, Path)):  # a file: float64 copies; in-memory: live float32 views
            self._layers = [(np.ascontiguousarray(w, np.float64), b.astype(np.float64)) for w, b in self._layers]
        log_std = state.get("log_std")
        self._std = None if log_std is None else np.exp(np.asarray(log_std.detach().numpy(), dtype=np.float64))
        act = str((card or {}).get("policy", {}).get("activation", "tanh")).lower()
        if act not in _ACTIVATIONS:
            raise UserError(f"adversary activation {act!r} is not supported; use one of {', '.join(_ACTIVATIONS)}")
        self._act = _ACTIVATIONS[act]
        self.in_dim = self._layers[0][0].shape[0]

    @staticmethod
    def _resolve(adversary, obs_norm):
        if isinstance(adversary, (str, Path)):
            zip_path, card = read_card(adversary)
            return card, _load_state(zip_path), _load_obs_norm(zip_path), None
        policy = getattr(adversary, "policy", None)
        if policy is None or not hasattr(policy, "state_dict"):
            raise TypeError(f"adversary must be a path or an SB3 PPO model, got {type(adversary).__name__}")
        live = obs_norm if hasattr(obs_norm, "obs_rms") else None
        if live is None and obs_norm is None and hasattr(adversary, "get_vec_normalize_env"):
            live = adversary.get_vec_normalize_env()
        card = getattr(adversary, "adversary_card", None)
        return card, policy.state_dict(keep_vars=False), (None if live is not None else obs_norm), live

    def _check_card(self, card: dict[str, Any], env_id: str | None) -> None:
        threat = card.get("threat", {})
        src = card.get("victim", {}).get("name", "its victim")
        if env_id is not None and card.get("env_id") != env_id:
            raise UserError(f"adversary was trained on {card.get('env_id')!r}, not {env_id!r}; train one for "
                             f"{env_id} with `robust-rl adversary train --env {env_id}`")
        want = {"spatial": norm_name(self.spatial_p), "temporal": norm_name(self.temporal_p),
                "horizon": self.horizon if not self.per_step else 1, "per_step": self.per_step}
        have = {"spatial": threat.get("spatial"), "temporal": threat.get("temporal"),
                "horizon": 1 if threat.get("per_step") else threat.get("horizon"),
                "per_step": bool(threat.get("per_step", False))}
        for key in want:
            if want[key] != have[key]:
                raise UserError(f"adversary (vs {src}) was trained for {key}={have[key]!r}, not {want[key]!r}; "
                                 "attack with its threat model or train one for this one")
        if bool(threat.get("relative", False)) != self.relative:
            raise UserError(f"adversary was trained with relative={threat.get('relative')}; pass the same units")
        budgets = [float(b) for b in threat.get("budgets", [])]
        if budgets and threat.get("budget_conditioned"):
            lo, hi = min(budgets), max(budgets)
            if not lo - 1e-9 <= self.budget <= hi + 1e-9:
                raise UserError(f"budget {self.budget:g} is outside the adversary's training range [{lo:g}, {hi:g}]; "
                                 "use a budget in that range or train one over a grid that covers it")
        elif budgets and not any(math.isclose(self.budget, b, rel_tol=1e-9, abs_tol=1e-12) for b in budgets):
            raise UserError(f"adversary was trained for budget {budgets[0]:g}, not {self.budget:g}; pass --budget "
                             f"{budgets[0]:g} or train a budget-conditioned one (several --budget values)")

    # -- the policy ---------------------------------------------------------------------------------------------
    def normalize(self, x: np.ndarray) -> np.ndarray:
        norm, std = self._norm, self._norm_std
        if self._live_norm is not None:  # read live (alternation updates the statistics)
            rms = self._live_norm.obs_rms
            norm = {"mean": rms.mean, "var": rms.var, "epsilon": self._live_norm.epsilon,
                    "clip_obs": self._live_norm.clip_obs}
        if norm is None:
            return np.asarray(x, dtype=np.float64)
        if std is None or self._live_norm is not None:
            std = np.sqrt(norm["var"] + norm["epsilon"])
        z = (x - norm["mean"]) / std
        return _clip(z, -norm["clip_obs"], norm["clip_obs"])

    def policy_mean(self, x: np.ndarray) -> np.ndarray:
        """The actor's mean u (before clipping) for adversary observations ``x`` (m, in_dim)."""
        if x.shape[1] != self.in_dim:
            raise UserError(f"adversary expects observations of size {self.in_dim} (env obs + action + 2"
                             f"{' + 1' if self.budget_scale else ''}), got {x.shape[1]}; use the env it was trained on")
        h = self.normalize(x).astype(self._layers[0][0].dtype, copy=False)  # one dtype: BLAS, no casts
        for w, b in self._layers[:-1]:
            h = self._act(h @ w + b)
        w, b = self._layers[-1]
        return h @ w + b

    def _raw(self, x, rows):
        u = self.policy_mean(x)
        if not self.policy_deterministic and self._std is not None:
            u = u + self._std * self.rng.standard_normal(u.shape)
        return u

    def config(self) -> dict[str, Any]:
        cfg = {**super().config(), "adversary": self.source, "deterministic_policy": self.policy_deterministic}
        if self.card:
            cfg["adversary_env_id"] = self.card.get("env_id")
            cfg["adversary_victim_sha256"] = self.card.get("victim", {}).get("sha256")
            cfg["budget_conditioned"] = bool(self.card.get("threat", {}).get("budget_conditioned"))
        if self.checkpoint:  # only where a per-budget selection routed this budget (older configs unchanged)
            cfg["checkpoint"] = self.checkpoint
        return cfg
