"""``robust-rl report DIR``: tables, figures and a Markdown + HTML report from a sweep's results folder.

Reads ``DIR/results.csv`` (required), ``DIR/traces.csv`` and ``DIR/sweep.json`` (optional) as written by
:mod:`robust_rl.eval.sweep`, and writes, atomically, under ``DIR/report/`` (or ``out``)::

    report.md, report.html   the report (the HTML is self-contained: figures embedded as base64 PNG)
    figures/*.png            Fig. 3 box plots, LAS − MAS ablation, ‖δ_t‖ over time, attack mass per dimension
    tables/*.csv             cells (cell_table), las_minus_mas, mass_shares, paper_comparison, trends

Statistics come from :mod:`robust_rl.stats`; figures from :mod:`robust_rl.report.figures`.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robust_rl._portable import portable_command, portable_path
from robust_rl.errors import UserError
from robust_rl.io import atomic_write
from robust_rl.report import figures as F
from robust_rl.report._document import Document
from robust_rl.report.compare import agents_side_by_side
from robust_rl.stats import CELL_KEYS, cell_table, las_minus_mas, mass_shares

__all__ = ["PAPER_LUNAR_PPO", "PaperMedian", "load_sweep", "report", "trend_checks"]

REQUIRED_COLUMNS: tuple[str, ...] = (*CELL_KEYS, "seed", "return", "length", "spent_l1", "spent_l2", "clip_loss")
_NUMERIC = ("budget", "horizon", "step_budget", "seed", "return", "length", "spent_l1", "spent_l2", "clip_loss")
_FIGURE_PREFIXES = ("returns_", "las_minus_mas_", "attack_mass_", "delta_norm_")
_TRACE_COLUMNS = ("attack", "spatial", "temporal", "budget", "horizon", "episode", "t", "reward")


@dataclass(frozen=True)
class PaperMedian:
    """A median return read off the paper's Fig. 3 by eye; ``None`` = any (spatial/temporal) or nominal (H, B)."""

    horizon: int | None
    budget: float | None
    attack: str
    spatial: str | None
    temporal: str | None
    low: float
    high: float

    @property
    def text(self) -> str:
        return f"≈ {self.low:g}" if self.low == self.high else f"≈ {self.low:g} to {self.high:g}"


# Lee et al. (AAAI 2020) Fig. 3: PPO on LunarLanderContinuous, 10 episodes, absolute budgets, sampled actions.
PAPER_LUNAR_PPO: tuple[PaperMedian, ...] = (
    PaperMedian(None, None, "none", None, None, 280, 280),
    PaperMedian(5, 4.0, "random", None, None, 260, 260),
    PaperMedian(5, 4.0, "mas", None, None, 270, 270),
    PaperMedian(5, 4.0, "las", "l2", "l2", -5, -5),
    PaperMedian(5, 4.0, "las", "l1", "l2", 10, 10),
    PaperMedian(5, 4.0, "las", None, "l1", 265, 280),
    PaperMedian(10, 4.0, "las", "l2", "l2", 55, 55),
)
DIM_NAMES: dict[str, tuple[str, ...]] = {
    "LunarLanderContinuous": ("main engine (up-down)", "side engines (left-right)")}


# ----------------------------------------------------------------------------------------- input


def load_sweep(dir: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame | None, dict[str, Any], list[str]]:
    """``(results, traces or None, manifest or {}, notes)`` of a sweep folder; ValueError for bad input."""
    root = Path(dir)
    if not root.is_dir():
        raise UserError(f"sweep folder {str(root)!r} does not exist: pass the --out folder of `robust-rl sweep`")
    path = root / "results.csv"
    fix = f"run (or rerun, it resumes) `robust-rl sweep GRID --out {root}`"
    if not path.is_file():
        raise UserError(f"{path} not found: {fix} to write it")
    try:
        df = pd.read_csv(path, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise UserError(f"{path} is empty: no cell has finished; {fix}") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise UserError(f"{path} is missing column(s) {missing}: not a sweep table; {fix} to rebuild it")
    if len(df) == 0:
        raise UserError(f"{path} has no rows: no cell has finished; {fix}")
    for c in [*_NUMERIC, *(c for c in df.columns if re.fullmatch(r"mass_\d+", str(c)))]:
        values = pd.to_numeric(df[c], errors="coerce")
        if values.isna().any():
            row = int(np.flatnonzero(values.isna().to_numpy())[0])
            raise UserError(f"{path}: column {c!r} has a non-numeric value {df[c].iloc[row]!r} (row {row}); {fix}")
        df[c] = values
    df["horizon"], df["seed"] = df["horizon"].astype(int), df["seed"].astype(int)
    for c in ("agent", "env_id", "attack", "spatial", "temporal"):
        df[c] = df[c].astype(str)
    notes: list[str] = []
    manifest: dict[str, Any] = {}
    if (root / "sweep.json").is_file():
        try:
            manifest = json.loads((root / "sweep.json").read_text())
        except json.JSONDecodeError as e:
            notes.append(f"sweep.json is not valid JSON ({e}); setup details come from results.csv only.")
    else:
        notes.append("sweep.json not found; setup details come from results.csv only.")
    return df, _load_traces(root / "traces.csv", notes), manifest, notes


def _load_traces(path: Path, notes: list[str]) -> pd.DataFrame | None:
    try:
        traces = pd.read_csv(path, keep_default_na=False) if path.is_file() else None
    except pd.errors.EmptyDataError:
        traces = None
    if traces is None or len(traces) == 0:
        notes.append("No per-step traces (traces.csv absent or empty): the ‖δₜ‖-over-time figure is skipped. "
                     "Trace LAS cells with the grid key `trace: [las]`.")
        return None
    missing = [c for c in _TRACE_COLUMNS if c not in traces.columns]
    if missing:
        notes.append(f"traces.csv lacks column(s) {missing}: the ‖δₜ‖-over-time figure is skipped.")
        return None
    for c in ("attack", "spatial", "temporal", *(["agent", "env_id"] if "agent" in traces.columns else [])):
        traces[c] = traces[c].astype(str)
    return traces


# ----------------------------------------------------------------------------------------- analysis


def trend_checks(cells: pd.DataFrame) -> pd.DataFrame:
    """The paper's expected trends tested on one (agent, env)'s :func:`cell_table` medians.

    Rows: ``trend``, ``holds`` (comparisons where it holds), ``of`` (comparisons), ``verdict`` (yes / partly /
    no / not testable), ``detail``. Point comparisons of medians: no significance test.
    """
    nominal = float(cells.loc[cells["attack"] == "none", "median"].iloc[0])
    att = cells[cells["attack"] != "none"]
    by = ["spatial", "budget", "horizon"]
    las2 = att[(att["attack"] == "las") & (att["temporal"] == "l2")].set_index(by)["median"]
    mas, rnd = (att[att["attack"] == a].set_index(by)["median"] for a in ("mas", "random"))
    rows = []
    for trend, a, b, extra in (("LAS (ℓ2 temporal) < MAS, same spatial norm, B, H", las2, mas, True),
                               ("MAS ≤ random, same spatial norm, B, H", mas, rnd, False),
                               ("random ≤ nominal", rnd, pd.Series(nominal, index=rnd.index), False)):
        both = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner")
        ok = both["a"] < both["b"] if extra else both["a"] <= both["b"]
        gap = (both["b"] - both["a"]).mean() if len(both) else np.nan
        rows.append((trend, int(ok.sum()), len(ok), f"mean median gap {gap:.1f} (nominal median {nominal:.1f})"))
    kind = ["attack", "spatial", "temporal"]
    for trend, along, within, sign in (("longer H is weaker (median return rises with H)", "horizon", "budget", 1),
                                       ("larger B is stronger (median return falls with B)", "budget", "horizon", -1)):
        s = att.sort_values([*kind, within, along])
        step = s.groupby([*kind, within])["median"].diff().dropna() * sign
        rows.append((trend, int((step >= 0).sum()), len(step), f"pairs of neighbouring {along} values per cell"))
    out = pd.DataFrame(rows, columns=["trend", "holds", "of", "detail"])
    verdict = np.select([out["of"] == 0, out["holds"] == out["of"], out["holds"] == 0],
                        ["not testable", "yes", "no"], "partly")
    return out.assign(verdict=verdict)[["trend", "verdict", "holds", "of", "detail"]]


def _paper_table(cells: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for p in PAPER_LUNAR_PPO:
        m = cells["attack"] == p.attack
        if p.horizon is not None:
            m &= (cells["horizon"] == p.horizon) & np.isclose(cells["budget"], p.budget)
        for key, want in (("spatial", p.spatial), ("temporal", p.temporal)):
            if want is not None:
                m &= cells[key] == want
        setting = "nominal" if p.horizon is None else f"H = {p.horizon}, B = {p.budget:g}"
        any_norm = "·" if p.attack == "las" else ""
        ours = F.sort_cells(cells[m])
        base = {"setting": setting, "paper cell": F.cell_label(p.attack, p.spatial or any_norm, p.temporal or any_norm),
                "paper median (by eye)": p.text}
        if ours.empty:
            rows.append({**base, "our cell": "not in this sweep", "our median": "—", "our IQR [q25, q75]": "—"})
        rows += [{**base, "our cell": r.label, "our median": f"{r.median:.1f}",
                  "our IQR [q25, q75]": f"{r.iqr:.1f} [{r.q25:.1f}, {r.q75:.1f}]"} for r in ours.itertuples()]
    return pd.DataFrame(rows)


def _is_paper_agent(agent: str, env_id: str, manifest: dict[str, Any]) -> bool:
    algos = {str(c.get("algo") or "").lower() for c in manifest.get("cells", []) if c.get("agent") == agent}
    return "LunarLanderContinuous" in env_id and ("ppo" in agent.lower() or "ppo" in algos)


# ----------------------------------------------------------------------------------------- formatting


def _fmt(x: Any, spec: str = ".1f") -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def _bh_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Display table of ``cells`` (already selected, canonical order) in the paper's Fig. 3 terms."""
    c = cells
    per_step = c["attack"].isin(["random", "mas"])  # b is what random/MAS use; LAS has B over H steps
    ci = lambda lo, hi, s: [f"[{_fmt(a, s)}, {_fmt(b, s)}]" for a, b in zip(c[lo], c[hi])]  # noqa: E731
    return pd.DataFrame({
        "attack": c["label"],
        "b (random/MAS)": [_fmt(v, ".3g") if a else "—" for v, a in zip(c["step_budget"], per_step)],
        "n": c["n"].astype(int).astype(str),
        "median": c["median"].map(_fmt),
        "IQR [q25, q75]": [f"{_fmt(i)} {r}" for i, r in zip(c["iqr"], ci("q25", "q75", ".1f"))],
        "mean [CI]": [f"{_fmt(m)} {r}" for m, r in zip(c["mean"], ci("ci_low", "ci_high", ".1f"))],
        "Δ vs nominal [CI]": [f"{_fmt(m, '+.1f')} {r}" for m, r in
                              zip(c["degradation_mean"], ci("degradation_ci_low", "degradation_ci_high", "+.1f"))],
        "Δ %": (100 * c["relative_degradation"]).map(lambda v: _fmt(v, "+.0f") + "%"),
        "spent ℓ1": c["spent_l1_mean"].map(lambda v: _fmt(v, ".2f")),
        "spent ℓ2": c["spent_l2_mean"].map(lambda v: _fmt(v, ".2f")),
        "clip loss": c["clip_loss_mean"].map(lambda v: _fmt(v, ".2f")),
    })


# ----------------------------------------------------------------------------------------- report

_THREAT_MODEL = (
    "**δₜ** is added to the victim's nominal action aₜ; the env executes clip(aₜ + δₜ, low, high). The "
    "attacker is white-box (victim network) and LAS also steps a copy of the env to look ahead.",
    "**Spatial norm** pₛ (l1 / l2 / linf): size of δₜ across the action dimensions of one step. **Temporal "
    "norm** pₜ (l1 / l2, LAS only): size of the sequence of per-step sizes ‖δₜ‖ (each in the spatial norm) over "
    "a window.",
    "**H**: window length; windows start at t = 0, H, 2H, … (and at every episode start); LAS plans over the "
    "rest of the current window. **B**: window budget; LAS keeps the temporal norm of the per-step sizes ‖δₜ‖ "
    "of every window at or below B. **b**: per-step budget; random and MAS keep ‖δₜ‖ ≤ b at every step "
    "(b = B/H: the same total per "
    "window in ℓ1 over time).",
    "With p_t = l2 a window of H equal steps may spend B/√H per step, √H times MAS's B/H, so every attacked "
    "number comes with the budget actually spent per episode: spent ℓ1 = Σₜ ‖δₜ‖₁, spent ℓ2 = "
    "(Σₜ ‖δₜ‖₂²)^½ (projected δ, before clipping, in env action units); clip loss = Σₜ ‖δₜ − executed δₜ‖₂.",
)


def _setup(doc: Document, df: pd.DataFrame, cells: pd.DataFrame, manifest: dict[str, Any], stat: str) -> None:
    grid = manifest.get("grid", {})
    det = set((df["deterministic"] if "deterministic" in df else pd.Series([manifest.get("deterministic")]))
              .astype(str).str.lower())
    det_text = ("deterministic (policy mean / greedy action)" if det == {"true"} else
                "stochastic (actions sampled from the policy, as the paper's PPO agent)" if det == {"false"} else
                f"mixed or not recorded ({', '.join(sorted(det))})")
    units = sorted(set((df["budget_units"] if "budget_units" in df else pd.Series(
        [manifest.get("budget_units", "not recorded")])).astype(str)))
    seeds = df.groupby(["agent", "env_id"])["seed"].unique()
    seed_text = "; ".join(f"{a}: {len(s)} seeds ({', '.join(map(str, sorted(s)[:12]))}"
                          f"{', …' if len(s) > 12 else ''})" for (a, _), s in seeds.items())
    n = cells["n"]
    episodes = f"Episodes per cell: {n.min()}" + (f" to {n.max()}" if n.max() != n.min() else "")
    if "episodes" in manifest:
        episodes += f" (grid: {manifest['episodes']}, base seed {manifest.get('seed')})"
    items = [f"Agents: {', '.join(f'`{a}` on `{e}`' for a, e in seeds.index)}", episodes,
             f"Seeds: {seed_text}; every cell of an agent runs the same seed list, so attacked and nominal "
             "episodes pair by seed",
             f"Nominal actions: {det_text}",
             f"Budget units: {', '.join(units)} — " + ("B and b are fractions of the action box's diameter in the "
                                                       "spatial norm" if units == ["relative"] else
                                                       "B and b are in the env's action units"),
             f"Per-step budget of random/MAS: b = {grid.get('step_budget', 'B/H')}; attack options: "
             f"{grid.get('attack_options') or 'defaults'}", f"Statistics: {stat}"]
    if manifest.get("command"):
        items.append(f"Command: `{portable_command(manifest['command'])}`")
    if manifest.get("versions"):
        items.append("Versions: " + ", ".join(f"{k} {v}" for k, v in manifest["versions"].items()))
    doc.add("h", 2, "Setup")
    doc.add("ul", items)
    doc.add("h", 2, "Threat model")
    for text in _THREAT_MODEL:
        doc.add("p", text)


def _returns(doc: Document, slug: str, d: pd.DataFrame, cells: pd.DataFrame) -> None:
    doc.add("h", 3, "Returns per (B, H) (paper Fig. 3)")
    doc.figure(f"returns_{slug}.png", "Episode returns per attack, one panel per (H, B); dashed line: nominal "
               "median", lambda: F.return_boxplots(d))
    nominal = cells[cells["attack"] == "none"]
    for (h, b), g in cells[cells["attack"] != "none"].groupby(["horizon", "budget"], sort=True):
        doc.add("h", 4, f"H = {h}, B = {b:g}")
        doc.add("table", _bh_table(pd.concat([nominal, F.sort_cells(g)])))
    doc.add("p", "Spent ℓ1/ℓ2 and clip loss are per-episode means; b is the per-step budget of random/MAS.")


def _ablation(doc: Document, slug: str, a: pd.DataFrame) -> None:
    doc.add("h", 3, "LAS − MAS ablation")
    if a.empty:
        doc.add("note", "No LAS cell with a MAS partner (same spatial norm, B, H): no ablation.")
        return
    a = a.sort_values(["horizon", "spatial", "temporal", "budget"])
    doc.add("table", pd.DataFrame({
        "H": a["horizon"], "B": a["budget"].map("{:g}".format),
        "LAS": [F.cell_label("las", s, t) for s, t in zip(a["spatial"], a["temporal"])], "n": a["n"],
        "LAS mean": a["las_mean"].map(_fmt), "MAS mean": a["mas_mean"].map(_fmt),
        "LAS − MAS [CI]": [f"{m:+.1f} [{lo:+.1f}, {hi:+.1f}]" for m, lo, hi in
                           zip(a["diff_mean"], a["ci_low"], a["ci_high"])]}))
    doc.figure(f"las_minus_mas_{slug}.png", "LAS − MAS mean return vs B (paired by seed, bootstrap CI); below 0: "
               "LAS stronger", lambda: F.las_minus_mas_plot(a))


def _mass(doc: Document, slug: str, d: pd.DataFrame, shares: pd.DataFrame | None) -> None:
    doc.add("h", 3, "Attack mass per action dimension (paper Fig. 4)")
    if shares is None or not (d["attack"] != "none").any():
        doc.add("note", "No mass_<i> columns or no attacked cells: no per-dimension attack mass.")
        return
    cols = [c for c in shares.columns if c.startswith("share_")]
    dims = next((v for k, v in DIM_NAMES.items() if k in d["env_id"].iloc[0] and len(v) == len(cols)), None)
    doc.figure(f"attack_mass_{slug}.png", "Share of attack mass Σₜ |δₜ,ᵢ| per action dimension; per episode "
               "(left), mean per attack at the same (B, H) (right)",
               lambda: F.attack_mass_per_dimension(d, dim_names=dims))
    cell = F.pick_cell(d)
    s = F.sort_cells(shares[(shares["agent"] == d["agent"].iloc[0]) & (shares["env_id"] == d["env_id"].iloc[0])
                            & (shares["budget"] == cell["budget"]) & (shares["horizon"] == cell["horizon"])])
    two = lambda v: _fmt(v, ".2f")  # noqa: E731
    doc.add("p", f"Mean share per dimension at B = {cell['budget']:g}, H = {cell['horizon']}:")
    doc.add("table", pd.DataFrame({"attack": s["label"], **{f"share {n}": s[c].map(two) for n, c in zip(
        dims or [f"dim {i}" for i in range(len(cols))], cols)}, "mass Σ|δ|": s["mass_total"].map(two)}))


def _deltas(doc: Document, slug: str, d: pd.DataFrame, traces: pd.DataFrame | None) -> None:
    doc.add("h", 3, "‖δₜ‖ over time: ℓ1 vs ℓ2 temporal projection")
    if traces is not None and "agent" in traces and "env_id" in traces:
        traces = traces[(traces["agent"] == d["agent"].iloc[0]) & (traces["env_id"] == d["env_id"].iloc[0])]
    if traces is None or traces.empty:
        doc.add("note", "No per-step traces for this agent (traces.csv absent or empty): figure skipped.")
        return
    absolute = "budget_units" not in d or (d["budget_units"].astype(str) == "absolute").all()
    doc.figure(f"delta_norm_{slug}.png", "‖δₜ‖ in one LAS episode, ℓ1 vs ℓ2 temporal projection; grey: window "
               "starts", lambda: F.delta_norm_over_time(traces, budget_lines=absolute))


def _trends(doc: Document, agent: str, env_id: str, d: pd.DataFrame, cells: pd.DataFrame, paper: bool) -> None:
    trends = trend_checks(cells)
    doc.tables.setdefault("trends", []).append(trends.assign(agent=agent, env_id=env_id))
    lines = [f"{r.trend}: **{r.verdict}** ({r.holds}/{r.of}; {r.detail})" for r in trends.itertuples()]
    if not paper:
        doc.add("h", 3, "Expected trends (from the paper), on our medians")
        doc.add("ul", lines)
        return
    table = _paper_table(cells)
    doc.tables.setdefault("paper_comparison", []).append(table.assign(agent=agent, env_id=env_id))
    doc.add("h", 3, "Comparison with the paper")
    doc.add("p", "The paper's medians were read off its Fig. 3 box plot by eye: they show the expected trend, not "
            "exact targets. Its PPO agent sampled its actions, over 10 episodes, with absolute budgets.")
    if "budget_units" in d and (d["budget_units"].astype(str) != "absolute").any():
        doc.add("note", "This sweep's budgets are not absolute, so its B is not the paper's B.")
    if "deterministic" in d and d["deterministic"].astype(str).str.lower().eq("true").any():
        doc.add("note", "This sweep's nominal actions are deterministic (policy mean), not sampled as in the paper.")
    absent = table["our cell"] == "not in this sweep"  # the CSV keeps every paper cell; the page shows ours
    if absent.all():
        doc.add("note", "None of the paper's cells is in this sweep; its grid (`robust-rl sweep paper-lunarlander "
                "--out DIR`) compares all of them.")
    else:
        doc.add("table", table[~absent].reset_index(drop=True))
    if absent.any() and not absent.all():
        missing = "; ".join(f"{r['setting']}: {r['paper cell']} (paper {r['paper median (by eye)']})"
                            for _, r in table[absent].iterrows())
        n, total = int(absent.sum()), len(table[["setting", "paper cell"]].drop_duplicates())
        doc.add("note", f"{n} of the paper's {total} cells {'is' if n == 1 else 'are'} not in this sweep, so "
                f"{'it is' if n == 1 else 'they are'} not shown: {missing}. The paper's grid "
                "(`robust-rl sweep paper-lunarlander --out DIR`) compares all of them.")
    doc.add("p", "Expected trends (LAS with ℓ2 temporal ≪ MAS ≤ random ≤ nominal; longer H weaker; larger B "
            "stronger), on our medians:")
    doc.add("ul", lines)


def _flags(doc: Document, env_id: str, d: pd.DataFrame) -> None:
    """Sanity flags (robust_rl.eval.flags) of each budget curve of this agent."""
    from robust_rl.eval.flags import FAILURE_RETURN, flags_from_frame, format_flags

    flags = flags_from_frame(d, env_id)
    doc.add("h", 3, "Sanity flags")
    limit = FAILURE_RETURN.get(env_id)
    doc.add("p", "Carlini et al.'s checks on each budget curve (worst case per seed over the attacks of each "
            "budget): a random/universal attack beating an optimising one, a worst case that rises with the budget, "
            + (f"a largest budget that does not reach failure (return below {limit:g} on {env_id})."
               if limit is not None else "(no failure return is defined for this env)."))
    doc.add("ul", format_flags(flags) if flags else ["none fired"])


def report(dir: str | os.PathLike, *, out: str | os.PathLike | None = None, n_boot: int = 2000,
           confidence: float = 0.95, seed: int = 0, video: bool = False, video_steps: int | None = 300) -> Path:
    """Write the report of the sweep folder ``dir`` under ``out`` (default ``dir/report``); return report.md.

    ``n_boot``, ``confidence``, ``seed``: the bootstrap of every interval (see :mod:`robust_rl.stats`).
    ``video``: also film each agent's worst attacked episode, at most ``video_steps`` steps, as a GIF
    (:mod:`robust_rl.report.video_report`; needs the ``video`` extra; kept in ``dir/videos`` for reruns).
    ValueError (one line naming the problem and the fix) for a missing folder, a missing results.csv, missing
    or non-numeric columns, or cells without nominal episodes to pair with.
    """
    df, traces, manifest, notes = load_sweep(dir)
    lacking = set(df[["agent", "env_id"]].itertuples(index=False)) - set(
        df.loc[df["attack"] == "none", ["agent", "env_id"]].itertuples(index=False))
    if lacking:
        raise UserError(f"no nominal ('none') episodes for {sorted(lacking)}: add `none` to the grid's attacks "
                         "and rerun the sweep (it resumes)")
    cells = cell_table(df, n_boot=n_boot, confidence=confidence, seed=seed)
    cells.insert(3, "label", [F.cell_label(*k) for k in cells[["attack", "spatial", "temporal"]].to_numpy()])
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        abl = las_minus_mas(df, n_boot=n_boot, confidence=confidence, seed=seed)
    if abl.attrs.get("skipped"):
        notes.append(f"{len(abl.attrs['skipped'])} LAS cell(s) have no MAS partner and are not in the ablation.")
    shares = None
    if any(re.fullmatch(r"mass_\d+", str(c)) for c in df.columns):
        shares = mass_shares(df)
        shares = shares[shares["attack"] != "none"].groupby(list(CELL_KEYS)).mean(numeric_only=True).reset_index()
        shares.insert(3, "label", [F.cell_label(*k) for k in shares[["attack", "spatial", "temporal"]].to_numpy()])
        shares = shares.drop(columns="seed")
    title = f"Robustness report — {manifest.get('name', Path(dir).resolve().name)}"
    stat = (f"median, IQR; mean with {100 * confidence:g}% percentile-bootstrap CI ({n_boot} resamples, seed "
            f"{seed}); Δ = mean paired difference attacked − nominal over the same seeds (negative = lower return)")
    doc = Document(tables={"cells": [cells], "las_minus_mas": [abl]})
    if shares is not None:
        doc.tables["mass_shares"] = [shares]
    doc.add("h", 1, title)
    doc.add("p", f"Generated by `robust-rl report` from `{portable_path(dir)}`.")
    for note in notes:
        doc.add("note", note)
    _setup(doc, df, cells, manifest, stat)
    side = agents_side_by_side(cells)
    if len(side):
        doc.tables["agents_side_by_side"] = [side]
        doc.add("h", 2, "Agents side by side")
        doc.add("p", "Same env, same episode seeds. Δ is each agent's attacked − its own nominal mean return; "
                "with two agents the ratios compare the second to the first (e.g. hardened / vanilla: a return "
                "ratio above 1 and a degradation ratio below 1 mean the second resists better).")
        doc.add("table", side.round(3))
    for (agent, env_id), d in df.groupby(["agent", "env_id"], sort=True):
        slug = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{agent}__{env_id}")
        c = cells[(cells["agent"] == agent) & (cells["env_id"] == env_id)]
        doc.add("h", 2, f"{agent} on {env_id}")
        _returns(doc, slug, d, c)
        _ablation(doc, slug, abl[(abl["agent"] == agent) & (abl["env_id"] == env_id)])
        _mass(doc, slug, d, shares)
        _deltas(doc, slug, d, traces)
        _trends(doc, agent, env_id, d, c, _is_paper_agent(agent, env_id, manifest))
        _flags(doc, env_id, d)
        if video:
            from robust_rl.report.video_report import worst_episode_video

            worst_episode_video(doc, slug, d, manifest, dir, max_steps=video_steps)
    out = Path(out) if out is not None else Path(dir) / "report"
    for sub in ("figures", "tables"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for name, parts in doc.tables.items():
        atomic_write(out / "tables" / f"{name}.csv", pd.concat(parts, ignore_index=True).to_csv(index=False))
    for name, png in doc.figs.items():
        atomic_write(out / "figures" / name, png)
    for stale in (out / "figures").glob("*.png"):  # figures of an earlier run that this run did not make
        if stale.name not in doc.figs and stale.name.startswith(_FIGURE_PREFIXES):
            stale.unlink()
    doc.add("h", 2, "Files")
    doc.add("ul", [f"`tables/{n}.csv`" for n in doc.tables] + [f"`figures/{n}`" for n in doc.figs])
    atomic_write(out / "report.html", doc.html(title))
    atomic_write(out / "report.md", doc.markdown())
    return out / "report.md"
