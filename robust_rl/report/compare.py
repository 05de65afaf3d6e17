"""Agents side by side on the same env and seeds: the vanilla-vs-hardened table."""

from __future__ import annotations

import numpy as np
import pandas as pd

from robust_rl.attacks.order import attack_rank


def agents_side_by_side(cells: pd.DataFrame) -> pd.DataFrame:
    """One row per (env_id, attack cell), one column group per agent: mean return and degradation vs the
    agent's own nominal (paired seeds), from a ``stats.cell_table``. With exactly two agents (first = the
    reference, e.g. vanilla; second = e.g. hardened) also the ratio of attacked returns (NaN unless both are
    positive) and of degradations.
    Expects the columns of ``cell_table`` (agent, env_id, attack, spatial, temporal, budget, horizon, mean,
    degradation_mean, spent_l2_mean)."""
    keys = ["env_id", "attack", "spatial", "temporal", "budget", "horizon"]
    out = []
    for _env_id, c in cells.groupby("env_id", sort=True):
        agents = list(dict.fromkeys(c["agent"]))
        if len(agents) < 2:
            continue
        wide = None
        for agent in agents:
            part = c[c["agent"] == agent][keys + ["mean", "degradation_mean", "spent_l2_mean"]].rename(
                columns={"mean": f"{agent}: return", "degradation_mean": f"{agent}: Δ vs nominal",
                         "spent_l2_mean": f"{agent}: spent ℓ2"})
            wide = part if wide is None else wide.merge(part, on=keys, how="outer")
        if len(agents) == 2:
            a, b = agents
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = wide[f"{b}: return"] / wide[f"{a}: return"]
                # "twice the attacked return" only means something for positive returns
                wide["return ratio (2nd / 1st)"] = ratio.where((wide[f"{a}: return"] > 0) & (wide[f"{b}: return"] > 0))
                wide["degradation ratio (2nd / 1st)"] = wide[f"{b}: Δ vs nominal"] / wide[f"{a}: Δ vs nominal"]
        wide["_order"] = wide["attack"].map(attack_rank)
        out.append(wide.sort_values(["_order", "budget", "horizon", "spatial", "temporal"]).drop(columns="_order"))
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=keys)
