"""The saved ā adversary of the takeover kinds (PR-MDP, NR-MDP): its observation; its folder, read without unpickling.

``robust_rl.train.takeover_adversary`` trains it (PPO against a frozen victim) and writes a folder:

- ``adversary.zip``: SB3's save of the PPO model; only its ``policy.pth`` member is read here, with
  ``torch.load(weights_only=True)`` (tensors only: a pickled object inside is refused, never run);
- ``obs_norm.npz``: the VecNormalize statistics of its own training (``mean``, ``var``, ``epsilon``,
  ``clip_obs``), read with ``np.load(allow_pickle=False)``;
- ``card.json``: what it was trained for (``kind``, ``env_id``, the α grid, the victim, the training settings).

**Observation** (``takeover_observation``, shared by the training env and the loader, so both build it the same
way): the raw env observation, the agent's action as the env would execute it (clipped to the box) and α.

**Action**: u ∈ [−1, 1]^d, SB3's squashed convention: ``PolicyAdversary(units="unit")`` maps it to the box,
ā = low + (u + 1)(high − low)/2 (a threat file's ``learned: {units: unit}``).

``load_takeover_adversary(folder, alpha=α)`` returns a ``TakeoverPolicy``: ``policy(obs, actions) -> u`` (m, d),
the actor's mean at α (deterministic), a numpy forward pass over the actor's weights: the callable
``PolicyAdversary`` takes. A folder selected per α (its card's ``selection.per_alpha``) plays, at a grid α, that α's
chosen checkpoint.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks.executed import check_fraction
from robust_rl.attacks.learned import _ACTIVATIONS, _actor_layers, read_card
from robust_rl.errors import UserError, short

__all__ = ["CARD_KIND", "OBS_FEATURES", "TakeoverPolicy", "load_takeover_adversary", "read_takeover_card",
           "takeover_observation"]

CARD_KIND = "robust_rl.takeover_adversary"
OBS_FEATURES = ("env_obs", "agent_action_clipped", "alpha")
_NORM_KEYS = ("mean", "var", "epsilon", "clip_obs")


def takeover_observation(obs: np.ndarray, actions: np.ndarray, alpha: float) -> np.ndarray:
    """The adversary's observation rows (m, obs_dim + d + 1), float32: obs (m, ...) raw env observations, actions
    (m, d) the agent's clipped actions (env units), then α."""
    obs = np.asarray(obs)
    m = obs.shape[0]
    o, a = obs.reshape(m, -1), np.asarray(actions).reshape(m, -1)
    x = np.empty((m, o.shape[1] + a.shape[1] + 1), dtype=np.float32)
    x[:, : o.shape[1]], x[:, o.shape[1]:-1], x[:, -1] = o, a, float(alpha)
    return x


def read_takeover_card(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """(adversary.zip path, card) of an ā adversary folder (or its zip); a one-line UserError otherwise."""
    return read_card(path, kind=CARD_KIND, what="takeover-adversary", made_by="the ā trainer",
                     hint="; a δ adversary's folder does not play ā")


def _weights(zip_path: Path) -> dict[str, Any]:
    """The actor's tensors from ``policy.pth``, loaded with ``weights_only=True`` (nothing else of the zip is read)."""
    import torch

    try:
        with zipfile.ZipFile(zip_path) as archive:
            raw = archive.read("policy.pth")
    except (zipfile.BadZipFile, KeyError, OSError):
        raise UserError(f"{short(str(zip_path))} is not an SB3 model zip with policy.pth; retrain the adversary") \
            from None
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as exc:
        raise UserError(f"{short(str(zip_path))}: policy.pth is refused by torch.load(weights_only=True) "
                        f"({short(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, 80)}); it must hold "
                        "tensors only: retrain the adversary") from None
    if not isinstance(state, dict):
        raise UserError(f"{short(str(zip_path))}: policy.pth holds {type(state).__name__}, not a state dict")
    return state


def _statistics(zip_path: Path) -> dict[str, np.ndarray] | None:
    path = zip_path.parent / "obs_norm.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            norm = {k: np.asarray(z[k], dtype=np.float64) for k in _NORM_KEYS}
    except (ValueError, KeyError, OSError, zipfile.BadZipFile) as exc:
        raise UserError(f"obs_norm.npz of {short(str(path.parent))} is not plain numeric statistics with "
                        f"{', '.join(_NORM_KEYS)} "
                        f"({short(str(exc), 80)}); retrain the adversary") from None
    if not all(np.isfinite(v).all() for v in norm.values()) or (norm["var"] < 0).any():
        raise UserError(f"obs_norm.npz of {short(str(path.parent))}: its statistics are not finite (or a variance "
                        "is negative); retrain the adversary")
    return norm


class TakeoverPolicy:
    """``policy(obs, actions) -> u`` (m, d): the saved actor's mean at α for the raw observations and the agent's
    clipped actions (``PolicyAdversary`` with ``units="unit"`` maps u to the box)."""

    __name__ = "takeover_adversary"

    def __init__(self, *, layers, norm, activation: str, alpha: float, card: dict[str, Any], source: str):
        self.layers = [(np.ascontiguousarray(w, np.float64), np.asarray(b, np.float64)) for w, b in layers]
        self.norm, self.alpha, self.card, self.source = norm, float(alpha), card, source
        if activation not in _ACTIVATIONS:
            raise UserError(f"takeover adversary activation {activation!r} is not supported; use one of "
                            f"{', '.join(_ACTIVATIONS)}")
        self._act = _ACTIVATIONS[activation]
        self.in_dim = self.layers[0][0].shape[0]
        if norm is not None and norm["mean"].shape != (self.in_dim,):
            raise UserError(f"obs_norm.npz of {short(source)} is for {norm['mean'].shape} inputs, the policy reads "
                            f"{self.in_dim}; keep the folder the trainer wrote together")

    def __call__(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return self.forward(takeover_observation(obs, actions, self.alpha))

    def forward(self, x: np.ndarray) -> np.ndarray:
        """The actor's mean u for observation rows ``x`` built by ``takeover_observation`` (their α column is the
        α played)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.in_dim:
            raise UserError(f"takeover adversary expects {self.in_dim} inputs (env obs + action + α), got "
                            f"{x.shape[-1]}; use the env it was trained on ({self.card.get('env_id')})")
        if self.norm is not None:
            n = self.norm
            x = np.clip((x - n["mean"]) / np.sqrt(n["var"] + n["epsilon"]), -n["clip_obs"], n["clip_obs"])
        for w, b in self.layers[:-1]:
            x = self._act(x @ w + b)
        w, b = self.layers[-1]
        return x @ w + b

    def config(self) -> dict[str, Any]:
        return {"adversary": self.source, "alpha": self.alpha, "kind": self.card.get("threat", {}).get("kind"),
                "adversary_victim_sha256": self.card.get("victim", {}).get("sha256")}


def load_takeover_adversary(path: str | Path, *, alpha: float, kind: str | None = None,
                            env_id: str | None = None) -> TakeoverPolicy:
    """The ā policy of the folder ``path`` at ``alpha`` (module doc). ``kind`` and ``env_id``, when given, must be
    what it was trained for, and α must lie in its training grid's range; a one-line UserError otherwise."""
    alpha = check_fraction(alpha, "alpha")
    zip_path, card = read_takeover_card(path)
    threat = card.get("threat") or {}
    if kind is not None and threat.get("kind") != kind:
        raise UserError(f"takeover adversary {short(str(path))} was trained for {threat.get('kind')!r}, not {kind!r}; "
                        f"train one for {kind}")
    if env_id is not None and card.get("env_id") != env_id:
        raise UserError(f"takeover adversary {short(str(path))} was trained on {card.get('env_id')!r}, not "
                        f"{env_id!r}; train one for {env_id}")
    grid = [float(a) for a in threat.get("alphas") or []]
    if grid and not min(grid) - 1e-12 <= float(alpha) <= max(grid) + 1e-12:
        raise UserError(f"alpha {alpha!r} is outside the takeover adversary's training range [{min(grid):g}, "
                        f"{max(grid):g}]; use an α in that range or train over a grid that covers it")
    chosen = ((card.get("selection") or {}).get("per_alpha") or {}).get(f"{float(alpha):g}")
    if chosen is not None:  # selected per α: that α's best checkpoint (a folder inside this one)
        inner = zip_path.parent / chosen / "adversary.zip"
        if not inner.is_file() or ".." in Path(chosen).parts:
            raise UserError(f"takeover adversary {short(str(path))}: its card selects {short(chosen)} at α = "
                            f"{alpha:g}, which is not a checkpoint folder inside it; keep the folder together")
        zip_path = inner
    activation = str((card.get("policy") or {}).get("activation", "tanh")).lower()
    return TakeoverPolicy(layers=_actor_layers(_weights(zip_path)), norm=_statistics(zip_path),
                          activation=activation, alpha=alpha, card=card, source=str(path))
