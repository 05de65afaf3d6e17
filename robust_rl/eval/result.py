"""``EvalResult``: the per-episode records of one evaluation, data first."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.io import atomic_write


class ReturnSummary:
    """``mean_return`` and ``median_return`` of a subclass's ``returns`` property (one float per episode or
    seed)."""

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())

    @property
    def median_return(self) -> float:
        return float(np.median(self.returns))


@dataclass
class EvalResult(ReturnSummary):
    """records: one dict per episode (episode, seed, return, length, terminated, spent_l1, spent_l2,
    max_window_norm, clip_loss, mass[d]); config: agent, env, attack and its parameters, units, timing;
    traces: per-step rows (episode, t, reward, delta[d], executed_delta[d]) when asked for."""

    records: list[dict[str, Any]]
    config: dict[str, Any]
    traces: list[dict[str, Any]] = field(default_factory=list)

    @property
    def returns(self) -> np.ndarray:
        return np.array([r["return"] for r in self.records], dtype=np.float64)

    def to_records(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.records]

    def to_frame(self):
        """Tidy table: one row per episode, ``mass`` split into ``mass_0 .. mass_{d-1}``, plus the config."""
        import pandas as pd

        rows = []
        attack = self.config.get("attack", {})
        for r in self.records:
            row = {k: v for k, v in r.items() if k != "mass"}
            row.update({f"mass_{i}": m for i, m in enumerate(r["mass"])})
            row.update({"agent": self.config.get("agent"), "env_id": self.config.get("env_id"),
                        "attack": attack.get("attack", "none"), "spatial": attack.get("spatial", ""),
                        "temporal": attack.get("temporal", ""), "budget": attack.get("budget", 0.0),
                        "horizon": attack.get("horizon", 0), "budget_units": self.config.get("budget_units"),
                        "deterministic": self.config.get("deterministic")})
            rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        return {"mean_return": self.mean_return, "median_return": self.median_return,
                "std_return": float(self.returns.std()), "episodes": self.to_records(), "config": self.config}

    def to_json(self, path: str | os.PathLike) -> Path:
        return atomic_write(path, json.dumps(self.to_dict(), indent=1), mkdir=True)

    def summary(self) -> dict[str, float]:
        rets = self.returns
        spent_l2 = np.array([r["spent_l2"] for r in self.records])
        spent_l1 = np.array([r["spent_l1"] for r in self.records])
        return {"mean": float(rets.mean()), "std": float(rets.std()), "median": float(np.median(rets)),
                "min": float(rets.min()), "max": float(rets.max()),
                "mean_length": float(np.mean([r["length"] for r in self.records])),
                "spent_l1": float(spent_l1.mean()), "spent_l2": float(spent_l2.mean())}
