"""Figures of a sweep's results, built from its tidy tables and returned as ``matplotlib.figure.Figure``.

Every function is pure: it reads DataFrames in the episode-table schema of :mod:`robust_rl.stats`
(``results.csv``) or the per-step trace schema of ``traces.csv`` (``attack, spatial, temporal, budget,
horizon, episode, t, reward, delta_l1, delta_l2, delta_linf, delta_0..``), and returns a new ``Figure``
that is not attached to pyplot (no GUI backend, nothing shown; save it with ``fig.savefig``). Bad input
(missing columns, a selection that matches no rows) raises ``ValueError`` naming what is available.

Cells are labelled ``nominal``, ``random l2``, ``MAS l1``, ``LAS l2/l1`` (spatial / temporal norm).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from robust_rl.attacks.order import attack_rank
from robust_rl.errors import UserError
from robust_rl.stats import mass_shares

__all__ = ["ATTACK_COLORS", "cell_label", "return_boxplots", "las_minus_mas_plot", "delta_norm_over_time",
           "attack_mass_per_dimension", "pick_cell", "sort_cells"]

ATTACK_COLORS: dict[str, str] = {"nominal": "#9e9e9e", "random": "#4daf4a", "mas": "#377eb8",
                                 "las/l1": "#ff7f00", "las/l2": "#e41a1c"}
_NORM_RANK = {"": 0, "l1": 1, "l2": 2, "linf": 3}
# Preference when a default cell is chosen: LAS over MAS over random, l2 over l1 over linf.
_PREFER = {"attack": {"las": 0, "mas": 1, "random": 2}, "norm": {"l2": 0, "l1": 1, "linf": 2, "": 3}}


def cell_label(attack: str, spatial: str = "", temporal: str = "") -> str:
    """Display name of a cell: ``nominal``, ``random l2``, ``MAS l1``, ``LAS l2/l2`` (spatial/temporal)."""
    if attack == "none":
        return "nominal"
    name = {"mas": "MAS", "las": "LAS"}.get(attack, attack)
    norms = f"{spatial}/{temporal}" if temporal else spatial
    return f"{name} {norms}".strip()


def _labels(df: pd.DataFrame) -> pd.Series:
    return pd.Series([cell_label(a, s, t) for a, s, t in zip(df["attack"], df["spatial"], df["temporal"])],
                     index=df.index, dtype=object)


def sort_cells(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` sorted in canonical cell order (stable): attacks in ``ATTACK_ORDER`` (nominal, random, MAS, LAS, ...);
    norms l1 < l2 < linf."""
    rank = (df["attack"].map(attack_rank) * 100 + df["spatial"].map(_NORM_RANK).fillna(9) * 10
            + df["temporal"].map(_NORM_RANK).fillna(9))
    return df.iloc[np.argsort(rank.to_numpy(), kind="stable")]


def _label_order(df: pd.DataFrame) -> list[str]:
    """Distinct labels of ``df``'s cells in canonical order (see :func:`sort_cells`)."""
    kinds = sort_cells(df[["attack", "spatial", "temporal"]].drop_duplicates())
    return [cell_label(a, s, t) for a, s, t in kinds.itertuples(index=False)]


def _color(label: str) -> str:
    if label == "nominal":
        return ATTACK_COLORS["nominal"]
    if label.startswith("LAS"):
        return ATTACK_COLORS["las/l1" if label.endswith("/l1") else "las/l2"]
    return ATTACK_COLORS["mas" if label.startswith("MAS") else "random"]


def _require(df: Any, columns: Sequence[str], name: str) -> None:
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"{name} must be a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(f"{name} is missing column(s) {missing}; see the robust_rl.report.figures docstring")
    if len(df) == 0:
        raise UserError(f"{name} is empty (0 rows): nothing to plot")


def _one(df: pd.DataFrame, column: str, value: Any, name: str) -> tuple[pd.DataFrame, Any]:
    """Rows of ``df`` with ``column == value``; ``value=None`` needs ``df`` to hold a single value."""
    present = sorted(df[column].unique().tolist())
    if value is None:
        if len(present) != 1:
            raise UserError(f"{name} holds several {column} values {present}: pass {column}= to choose one")
        return df, present[0]
    sel = df[df[column] == value]
    if sel.empty:
        raise UserError(f"{name} has no rows with {column} == {value!r}; available: {present}")
    return sel, value


def _agent_env(df: pd.DataFrame, agent: str | None, env_id: str | None, name: str) -> tuple[pd.DataFrame, str, str]:
    df, agent = _one(df, "agent", agent, name) if "agent" in df.columns else (df, agent or "")
    df, env_id = _one(df, "env_id", env_id, name) if "env_id" in df.columns else (df, env_id or "")
    return df, agent, env_id


def pick_cell(df: pd.DataFrame, **fixed: Any) -> dict[str, Any]:
    """The keys (attack, spatial, temporal, budget, horizon) of one attacked cell of ``df``.

    Keys given in ``fixed`` (not None) must match; the others default to the largest budget, then the
    smallest horizon, then LAS over MAS over random and l2 over l1 over linf for both norms — i.e. LAS l2/l2
    at the largest B and smallest H when the grid has it. ValueError when no attacked row matches.
    """
    cand = df[df["attack"] != "none"]
    for key, value in fixed.items():
        if value is not None:
            cand = cand[cand[key] == value]
    if cand.empty:
        given = {k: v for k, v in fixed.items() if v is not None}
        raise UserError(f"no attacked rows match {given}; available cells: {_label_order(df[df.attack != 'none'])}")
    if fixed.get("budget") is None:
        cand = cand[cand["budget"] == cand["budget"].max()]
    if fixed.get("horizon") is None:
        cand = cand[cand["horizon"] == cand["horizon"].min()]
    rank = (cand["attack"].map(_PREFER["attack"]).fillna(9) * 100 + cand["spatial"].map(_PREFER["norm"]).fillna(9)
            * 10 + cand["temporal"].map(_PREFER["norm"]).fillna(9))
    best = cand.iloc[int(np.argmin(rank.to_numpy()))]
    return {k: best[k] for k in ("attack", "spatial", "temporal", "budget", "horizon")}


# ----------------------------------------------------------------------------------------- Fig. 3


def return_boxplots(df: pd.DataFrame, agent: str | None = None, env_id: str | None = None, *,
                    value: str = "return") -> Figure:
    """The paper's Fig. 3: box plots of episode ``value`` (return) per attack, one panel per (H, B).

    Rows of panels are horizons H (ascending), columns budgets B (ascending). Each panel holds, left to
    right, the nominal episodes (the same box in every panel, also drawn as a dashed line at its median),
    random and MAS per spatial norm and LAS per spatial/temporal norm, each box with its episodes as dots.
    The title gives the per-step budget b of the random/MAS cells. ``agent``/``env_id`` select one
    (agent, env) of ``df``; they may be omitted when ``df`` holds only one.
    """
    _require(df, ["attack", "spatial", "temporal", "budget", "horizon", value], "df")
    d, agent, env_id = _agent_env(df, agent, env_id, "df")
    nominal = d.loc[d["attack"] == "none", value].to_numpy(float)
    att = d[d["attack"] != "none"]
    if att.empty:
        raise UserError("df has no attacked rows (attack != 'none'): run random/MAS/LAS cells to compare")
    att = att.assign(label=_labels(att))
    order = _label_order(att)
    names = (["nominal"] if nominal.size else []) + order
    horizons, budgets = sorted(att["horizon"].unique()), sorted(att["budget"].unique())
    groups = {k: g[value].to_numpy(float) for k, g in att.groupby(["horizon", "budget", "label"])}
    steps = att[att["attack"] != "las"].groupby(["horizon", "budget"])["step_budget"].first().to_dict()
    fig = Figure(figsize=(max(3.5, 0.42 * len(names) + 1.0) * len(budgets), 3.6 * len(horizons) + 0.6),
                 layout="constrained")
    axes = fig.subplots(len(horizons), len(budgets), squeeze=False, sharey=True)
    pos = np.arange(1, len(names) + 1)
    rng = np.random.default_rng(0)  # jitter of the episode dots only
    for i, h in enumerate(horizons):
        for j, b in enumerate(budgets):
            ax = axes[i, j]
            data = ([nominal] if nominal.size else []) + [groups.get((h, b, lab), np.empty(0)) for lab in order]
            keep = [k for k, x in enumerate(data) if x.size]
            bp = ax.boxplot([data[k] for k in keep], positions=pos[keep], widths=0.6, patch_artist=True,
                            showfliers=False, medianprops={"color": "black"})
            for k, patch in zip(keep, bp["boxes"]):
                patch.set(facecolor=_color(names[k]), alpha=0.55)
            xs = np.concatenate([np.full(data[k].size, pos[k], float) for k in keep])
            ys = np.concatenate([data[k] for k in keep])
            ax.scatter(xs + rng.uniform(-0.15, 0.15, xs.size), ys, s=7, color="black", alpha=0.6, zorder=3)
            if nominal.size:
                ax.axhline(np.median(nominal), ls="--", lw=1, color=ATTACK_COLORS["nominal"], zorder=0)
            ax.set_xticks(pos, names, rotation=60, ha="right", fontsize=8)
            ax.set_xlim(0.4, len(names) + 0.6)
            step = steps.get((h, b), b / h)
            ax.set_title(f"H = {h}, B = {b:g}  (random/MAS b = {step:.3g})", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
        axes[i, 0].set_ylabel(f"episode {value}")
    fig.suptitle(f"Episode {value} per attack — {agent} on {env_id}\n(dashed: nominal median; dots: episodes)",
                 fontsize=10)
    return fig


# ----------------------------------------------------------------------------------------- ablation


def las_minus_mas_plot(ablation_df: pd.DataFrame, agent: str | None = None, env_id: str | None = None) -> Figure:
    """The paper's ablation: LAS − MAS mean return difference (paired by seed) against the budget B.

    ``ablation_df`` is the output of :func:`robust_rl.stats.las_minus_mas`. One panel per spatial norm;
    in it one line per (horizon H, temporal norm), each its own colour (solid = l2 temporal, dashed = l1
    temporal, as well), error bars = the bootstrap CI of the mean difference. Below zero, LAS lowers the return
    more than MAS at the same (B, H). The title wraps to the figure's width.
    """
    _require(ablation_df, ["spatial", "temporal", "budget", "horizon", "diff_mean", "ci_low", "ci_high"],
             "ablation_df")
    a, agent, env_id = _agent_env(ablation_df, agent, env_id, "ablation_df")
    spatials = sorted(a["spatial"].unique(), key=lambda s: _NORM_RANK.get(s, 9))
    pairs = sorted({(h, t) for h, t in zip(a["horizon"], a["temporal"])}, key=lambda p: (p[0], _NORM_RANK.get(p[1], 9)))
    palette = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#666666")
    colors = {pair: palette[k % len(palette)] for k, pair in enumerate(pairs)}
    width = max(6.4, 4.6 * len(spatials))
    fig = Figure(figsize=(width, 3.9), layout="constrained")
    axes = fig.subplots(1, len(spatials), squeeze=False, sharey=True)[0]
    span = float(np.ptp(a["budget"].to_numpy(float))) or 1.0
    lines = list(a.groupby(["spatial", "horizon", "temporal"], sort=True))
    for n, ((spatial, h, temporal), g) in enumerate(lines):
        ax = axes[spatials.index(spatial)]
        g = g.sort_values("budget")
        x = g["budget"].to_numpy(float) + (n - (len(lines) - 1) / 2) * 0.01 * span  # keep error bars apart
        y = g["diff_mean"].to_numpy(float)
        yerr = np.vstack([y - g["ci_low"].to_numpy(float), g["ci_high"].to_numpy(float) - y])
        ax.errorbar(x, y, yerr=yerr, marker="o", ms=4, capsize=3, color=colors[(h, temporal)],
                    ls="--" if temporal == "l1" else "-", label=f"H = {h}, temporal {temporal}")
    for ax, spatial in zip(axes, spatials):
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_title(f"spatial {spatial}", fontsize=10)
        ax.set_xlabel("window budget B")
        ax.set_xticks(sorted(a["budget"].unique()))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel("LAS − MAS mean return")
    import textwrap

    chars = int(width * 13)  # about as many 10-pt characters as fit across the figure
    title = [f"LAS − MAS mean return (paired by seed, bootstrap CI) — {agent} on {env_id}",
             "below 0: LAS lowers the return more than MAS at the same (B, H)"]
    fig.suptitle("\n".join(textwrap.fill(line, chars) for line in title), fontsize=10)
    return fig


# ----------------------------------------------------------------------------------------- δ over time


def delta_norm_over_time(traces_df: pd.DataFrame, *, agent: str | None = None, env_id: str | None = None,
                         spatial: str | None = None, budget: float | None = None, horizon: int | None = None,
                         episode: int | None = None, t_max: int | None = None,
                         budget_lines: bool = True) -> Figure:
    """‖δ_t‖ (in the spatial norm) over one episode of LAS, ℓ1 vs ℓ2 temporal projection, one panel each.

    Both panels use the same spatial norm, budget B, horizon H and episode index. Defaults: spatial l2 (or
    the first traced), the largest traced B, then the smallest H, the first traced episode (normally 0);
    ``t_max`` cuts the time axis.
    Grey vertical lines mark the start of each budget window (t = 0, H, 2H, ...; drawn when there are at
    most 150), the dotted line the per-step budget b = B/H that MAS gets at the same (B, H); each panel's
    title gives the episode's length, the summed reward shown and the largest window norm (the temporal norm of
    the per-step norms in one window), which the budget keeps at or below B. Each panel's time axis spans its
    own episode, so a short one (a crash) is not squeezed against a long one. With ``budget_lines=False``
    (relative budgets: B is a fraction of the action box while δ is in action units) the b line and the
    comparison with B are left out.
    """
    _require(traces_df, ["attack", "spatial", "temporal", "budget", "horizon", "episode", "t", "reward"],
             "traces_df")
    tr, agent, env_id = _agent_env(traces_df, agent, env_id, "traces_df")
    las = tr[tr["attack"] == "las"]
    if las.empty:
        raise UserError("traces_df has no LAS rows: trace the LAS cells (grid key `trace: [las]`)")
    if spatial is None:
        spatial = "l2" if (las["spatial"] == "l2").any() else sorted(las["spatial"].unique())[0]
    cell = pick_cell(las, attack="las", spatial=spatial, budget=budget, horizon=horizon)
    sel = las[(las["spatial"] == spatial) & (las["budget"] == cell["budget"]) & (las["horizon"] == cell["horizon"])]
    episode = int(sel["episode"].min()) if episode is None else episode
    sel, _ = _one(sel, "episode", episode, "traces_df (LAS, chosen B, H)")
    if t_max is not None:
        sel = sel[sel["t"] < t_max]
    col = f"delta_{spatial}"
    if col not in sel.columns:
        raise UserError(f"traces_df has no column {col!r} (the per-step ‖δ_t‖ in the {spatial} norm)")
    B, H = float(cell["budget"]), int(cell["horizon"])
    temporals = sorted(sel["temporal"].unique(), key=lambda s: _NORM_RANK.get(s, 9))
    fig = Figure(figsize=(9.0, 2.4 * len(temporals) + 0.6), layout="constrained")
    axes = fig.subplots(len(temporals), 1, squeeze=False, sharex=False, sharey=True)[:, 0]
    sub = {"l1": "1", "l2": "2", "linf": r"\infty"}.get(spatial, spatial)
    size = rf"$\|\delta_t\|_{{{sub}}}$"
    for ax, temporal in zip(axes, temporals):
        g = sel[sel["temporal"] == temporal].sort_values("t")
        t, norm = g["t"].to_numpy(int), g[col].to_numpy(float)
        p = 1.0 if temporal == "l1" else 2.0
        window = pd.Series(norm**p).groupby(t // H).sum().to_numpy() ** (1.0 / p)
        color = ATTACK_COLORS["las/l1" if temporal == "l1" else "las/l2"]
        ax.fill_between(t, norm, step="mid", alpha=0.3, color=color)
        ax.step(t, norm, where="mid", lw=0.9, color=color, label=size)
        starts = np.arange(0, t.max() + 1, H) if t.size else np.empty(0)
        if 0 < starts.size <= 150:
            ax.vlines(starts, 0, 1, transform=ax.get_xaxis_transform(), color="0.5", lw=0.5, alpha=0.6, zorder=2.5)
        if budget_lines:
            ax.axhline(B / H, ls=":", color="black", lw=1, label=f"MAS b = B/H = {B / H:.3g}")
        ax.set_title(f"LAS {spatial}/{temporal}: Σ reward {g['reward'].sum():.1f} over {t.size} steps, max window "
                     f"ℓ{p:g} norm {window.max(initial=0.0):.3g}" + (f" (B = {B:g})" if budget_lines else ""),
                     fontsize=9)
        if t.size:
            ax.set_xlim(-0.5, t.max() + 0.5)
        ax.set_ylabel(size)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    axes[-1].set_xlabel(f"time step t (grey lines: window starts, every H = {H} steps)")
    fig.suptitle(f"Perturbation size over time — {agent} on {env_id}, episode {episode}, B = {B:g}, H = {H}",
                 fontsize=10)
    return fig


# ----------------------------------------------------------------------------------------- Fig. 4


def attack_mass_per_dimension(df: pd.DataFrame, *, agent: str | None = None, env_id: str | None = None,
                              attack: str | None = None, spatial: str | None = None, temporal: str | None = None,
                              budget: float | None = None, horizon: int | None = None,
                              dim_names: Sequence[str] | None = None) -> Figure:
    """The paper's Fig. 4: how the attack mass Σ_t |δ_{t,i}| splits across action dimensions i.

    Left: for one attacked cell, per episode, the share of each dimension (stacked bars summing to 1).
    Right: the mean share per dimension (episodes with zero mass left out) of every attacked cell at the
    same (B, H), so random, MAS and LAS can be compared. The cell is chosen by :func:`pick_cell` from the
    given keys (default: LAS l2/l2 at the largest B and smallest H). ``dim_names`` labels the dimensions.
    """
    _require(df, ["attack", "spatial", "temporal", "budget", "horizon", "seed"], "df")
    d, agent, env_id = _agent_env(df, agent, env_id, "df")
    cell = pick_cell(d, attack=attack, spatial=spatial, temporal=temporal, budget=budget, horizon=horizon)
    same_bh = d[(d["attack"] != "none") & (d["budget"] == cell["budget"]) & (d["horizon"] == cell["horizon"])]
    shares = mass_shares(same_bh, id_columns=("attack", "spatial", "temporal", "seed", "episode"))
    cols = [c for c in shares.columns if c.startswith("share_")]
    names = list(dim_names) if dim_names is not None else [f"dim {i}" for i in range(len(cols))]
    if len(names) != len(cols):
        raise UserError(f"dim_names has {len(names)} names but the table has {len(cols)} action dimensions")
    colors = [f"C{i}" for i in range(len(cols))]
    chosen = shares[(same_bh["attack"] == cell["attack"]) & (same_bh["spatial"] == cell["spatial"])
                    & (same_bh["temporal"] == cell["temporal"])]
    chosen = chosen.sort_values("episode" if "episode" in chosen.columns else "seed")
    fig = Figure(figsize=(11.0, 3.8), layout="constrained")
    left, right = fig.subplots(1, 2, width_ratios=[1.4, 1.0])
    x = np.arange(len(chosen))
    vals = chosen[cols].to_numpy(float)
    bottom = np.nancumsum(np.hstack([np.zeros((len(vals), 1)), vals[:, :-1]]), axis=1)
    for i, (name, color) in enumerate(zip(names, colors)):
        left.bar(x, vals[:, i], bottom=bottom[:, i], color=color, label=name, width=0.8)
    ticks = chosen["episode"] if "episode" in chosen.columns else chosen["seed"]
    left.set_xticks(x, [str(v) for v in ticks], fontsize=7, rotation=90 if len(x) > 20 else 0)
    left.set_xlabel("episode" if "episode" in chosen.columns else "seed")
    left.set_ylabel("share of attack mass Σ_t|δ_t,i|")
    left.set_ylim(0, 1)
    label = cell_label(cell["attack"], cell["spatial"], cell["temporal"])
    left.set_title(f"{label}, B = {cell['budget']:g}, H = {cell['horizon']}: per episode", fontsize=9)
    fig.legend(*left.get_legend_handles_labels(), loc="outside lower center", ncol=len(names), fontsize=8)
    means = shares.assign(label=_labels(same_bh)).groupby("label")[cols].mean()
    order = [lab for lab in _label_order(same_bh) if lab in means.index]
    means = means.loc[order[::-1]].to_numpy(float)
    y = np.arange(len(order))
    start = np.nancumsum(np.hstack([np.zeros((len(means), 1)), means[:, :-1]]), axis=1)
    for i, (name, color) in enumerate(zip(names, colors)):
        right.barh(y, means[:, i], left=start[:, i], color=color, label=name, height=0.7)
    right.set_yticks(y, order[::-1], fontsize=8)
    right.set_xlim(0, 1)
    right.set_xlabel("mean share of attack mass")
    right.set_title(f"all attacks at B = {cell['budget']:g}, H = {cell['horizon']}", fontsize=9)
    fig.suptitle(f"Attack mass per action dimension — {agent} on {env_id}", fontsize=10)
    return fig
