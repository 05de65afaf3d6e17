"""Report and figures on a small hand-made sweep folder (fast: pandas + matplotlib Agg, no envs, no torch)."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from robust_rl.report import figures  # noqa: E402
from robust_rl.report.report import PAPER_LUNAR_PPO, report, trend_checks  # noqa: E402
from robust_rl.stats import cell_table  # noqa: E402

AGENT, ENV = "ppo-LunarLanderContinuous-v3", "LunarLanderContinuous-v3"
SEEDS = [11, 12, 13]
NOMINAL = np.array([280.0, 262.0, 290.0])  # per seed; mean 277.3 != median 280
BUDGETS, HORIZONS = [3.0, 4.0], [5, 10]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Return drop per unit of B * 5 / H: LAS with l2 temporal >> MAS > random (so the paper's trends hold).
DROP = {("random", ""): 3.0, ("mas", ""): 10.0, ("las", "l1"): 6.0, ("las", "l2"): 60.0}


def _cells(budgets: list[float] = BUDGETS, horizons: list[int] = HORIZONS) -> list[dict]:
    cells = [{"attack": "none", "spatial": "", "temporal": "", "budget": 0.0, "horizon": 0, "step_budget": 0.0}]
    for B in budgets:
        for H in horizons:
            for ps in ("l1", "l2"):
                for attack, temporals in (("random", [""]), ("mas", [""]), ("las", ["l1", "l2"])):
                    cells += [{"attack": attack, "spatial": ps, "temporal": pt, "budget": B, "horizon": H,
                               "step_budget": B / H} for pt in temporals]
    return cells


def _results(agent: str = AGENT, env_id: str = ENV, *, small: bool = False) -> pd.DataFrame:
    """The synthetic episode table; ``small``: one (B, H) = (4, 5) only, for tests that do not need the grid."""
    rng = np.random.default_rng(0)
    frames = []
    for i, c in enumerate(_cells([4.0], [5]) if small else _cells()):
        attacked = c["attack"] != "none"
        drop = DROP[(c["attack"], c["temporal"])] * c["budget"] * 5 / c["horizon"] if attacked else 0.0
        spent = np.full(3, c["step_budget"] * 300.0) * (1.0 + 0.1 * np.arange(3))
        share0 = {"none": 0.5, "random": 0.5, "mas": 0.6, "las": 0.8}[c["attack"]]
        frames.append(pd.DataFrame({
            "agent": agent, "env_id": env_id, **c, "budget_units": "absolute", "deterministic": True,
            "cell": f"cell{i}", "episode": np.arange(3), "seed": SEEDS,
            "return": NOMINAL - drop + (rng.normal(0.0, 0.2, 3) if attacked else 0.0),
            "length": 300, "terminated": True, "spent_l1": spent, "spent_l2": 0.7 * spent,
            "max_window_norm": c["budget"], "clip_loss": 0.05 * spent,
            "mass_0": share0 * spent, "mass_1": (1 - share0) * spent}))
    return pd.concat(frames, ignore_index=True)


def _traces() -> pd.DataFrame:
    t = np.arange(30)
    rows = []
    for temporal in ("l1", "l2"):  # l1: one spike per window; l2: spread out
        norm = np.where(t % 5 == 0, 3.5, 0.1) if temporal == "l1" else np.full(30, 4.0 / np.sqrt(5))
        d0, d1 = 0.8 * norm, 0.6 * norm  # l2 norm of (d0, d1) = norm
        rows.append(pd.DataFrame({
            "cell": f"las-{temporal}", "agent": AGENT, "env_id": ENV, "attack": "las", "spatial": "l2",
            "temporal": temporal, "budget": 4.0, "horizon": 5, "episode": 0, "t": t, "reward": 1.0,
            "delta_l1": d0 + d1, "delta_l2": norm, "delta_linf": d0, "delta_0": d0, "delta_1": d1}))
    return pd.concat(rows, ignore_index=True)


def make_sweep(root: Path, *, traces: bool = True, results: pd.DataFrame | None = None) -> Path:
    """A sweep folder as robust_rl.eval.sweep writes it: results.csv, traces.csv, sweep.json."""
    root.mkdir(parents=True, exist_ok=True)
    (results if results is not None else _results()).to_csv(root / "results.csv", index=False)
    if traces:
        _traces().to_csv(root / "traces.csv", index=False)
    manifest = {"name": "synthetic", "grid": {"step_budget": "B/H", "attack_options": {"steps": 25}},
                "cells": [{**c, "agent": AGENT, "algo": "ppo"} for c in _cells()], "episodes": 3, "seed": 0,
                "deterministic": True, "budget_units": "absolute", "versions": {"robust_rl": "0.1.0"},
                "command": "robust-rl sweep eval/synthetic.yaml --out X"}
    (root / "sweep.json").write_text(json.dumps(manifest))
    return root


def _md_table(md: str, heading: str) -> pd.DataFrame:
    """The first pipe table after the line ``heading`` in ``md``, as strings."""
    after = md.split(heading + "\n", 1)[1]
    lines = re.search(r"(^\|.*\|$\n?)+", after, flags=re.M).group(0).strip().splitlines()
    split = [[cell.strip() for cell in re.split(r"(?<!\\)\|", line)[1:-1]] for line in lines]
    return pd.DataFrame(split[2:], columns=split[0])


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, str]:
    root = make_sweep(tmp_path_factory.mktemp("sweep"))
    md_path = report(root, n_boot=200)
    return root, md_path.read_text()


# ----------------------------------------------------------------------------------------- outputs


def test_report_writes_valid_pngs(built) -> None:
    root, _ = built
    pngs = sorted((root / "report" / "figures").glob("*.png"))
    assert {p.name.split("_ppo")[0] for p in pngs} == {"returns", "las_minus_mas", "delta_norm", "attack_mass"}
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000, p.name
        img = mpimg.imread(p)
        assert img.shape[0] > 200 and img.shape[1] > 300, p.name
        colours = np.unique(img.reshape(-1, img.shape[-1])[::7], axis=0)
        assert len(colours) > 20, f"{p.name} is (nearly) a single colour"
    assert not list((root / "report").rglob(".*.tmp*")), "atomic writes must not leave temp files"


def test_markdown_median_and_spent_match_rows(built) -> None:
    root, md = built
    df = _results()
    table = _md_table(md, "#### H = 5, B = 4")
    las = df[(df.attack == "las") & (df.spatial == "l2") & (df.temporal == "l2") & (df.budget == 4) & (df.horizon == 5)]
    row = table[table["attack"] == "LAS l2/l2"].iloc[0]
    assert row["median"] == f"{np.median(las['return']):.1f}"
    assert row["spent ℓ1"] == f"{las['spent_l1'].mean():.2f}"
    assert row["spent ℓ2"] == f"{las['spent_l2'].mean():.2f}"
    delta = (las.sort_values("seed")["return"].to_numpy() - NOMINAL).mean()
    assert row["Δ vs nominal [CI]"].startswith(f"{delta:+.1f} [")
    assert table["attack"].tolist()[:3] == ["nominal", "random l1", "random l2"]  # nominal reference row first
    assert table.loc[table["attack"] == "nominal", "median"].item() == f"{np.median(NOMINAL):.1f}"
    assert set(table["attack"]) >= {"MAS l1", "MAS l2", "LAS l1/l1", "LAS l1/l2", "LAS l2/l1", "LAS l2/l2"}
    cells = pd.read_csv(root / "report" / "tables" / "cells.csv", keep_default_na=False)
    assert len(cells) == len(_cells())


def test_las_minus_mas_matches_hand_computation(built) -> None:
    root, md = built
    df = _results()
    pick = (df.spatial == "l2") & (df.budget == 4) & (df.horizon == 5)
    las = df[pick & (df.attack == "las") & (df.temporal == "l2")].sort_values("seed")["return"].to_numpy()
    mas = df[pick & (df.attack == "mas")].sort_values("seed")["return"].to_numpy()
    hand = float(np.mean(las - mas))
    table = _md_table(md, "### LAS − MAS ablation")
    row = table[(table["H"] == "5") & (table["B"] == "4") & (table["LAS"] == "LAS l2/l2")].iloc[0]
    assert row["LAS − MAS [CI]"].startswith(f"{hand:+.1f} [")
    csv = pd.read_csv(root / "report" / "tables" / "las_minus_mas.csv", keep_default_na=False)
    got = csv[(csv.spatial == "l2") & (csv.temporal == "l2") & (csv.budget == 4) & (csv.horizon == 5)]
    assert got["diff_mean"].item() == pytest.approx(hand)
    assert len(csv) == 2 * 2 * 2 * 2  # every LAS cell has a MAS partner


def test_html_is_self_contained(built) -> None:
    root, _ = built
    page = (root / "report" / "report.html").read_text()
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    assert len(images) == len(list((root / "report" / "figures").glob("*.png"))) == 4
    assert all(base64.b64decode(img)[:8] == PNG_MAGIC for img in images)
    assert "src='figures/" not in page and "<table" in page and "<style>" in page


def test_report_states_setup_and_threat_model(built) -> None:
    _, md = built
    for needle in (AGENT, ENV, "Episodes per cell: 3", "3 seeds (11, 12, 13)", "Nominal actions: deterministic",
                   "Budget units: absolute", "**B**: window budget", "**H**: window length",
                   "**b**: per-step budget", "**Spatial norm**", "**Temporal norm**"):
        assert needle in md, needle


def test_paper_comparison_and_trends(built) -> None:
    _, md = built
    assert "### Comparison with the paper" in md and "by eye" in md
    table = _md_table(md, "### Comparison with the paper")
    row = table[(table["setting"] == "H = 5, B = 4") & (table["our cell"] == "LAS l2/l2")].iloc[0]
    df = _results()
    las = df[(df.attack == "las") & (df.spatial == "l2") & (df.temporal == "l2") & (df.budget == 4) & (df.horizon == 5)]
    assert row["paper median (by eye)"] == "≈ -5" and row["our median"] == f"{np.median(las['return']):.1f}"
    assert len(table[table["paper cell"] == "random"]) == 2  # paper's random vs our random l1 and l2
    assert "LAS (ℓ2 temporal) < MAS, same spatial norm, B, H: **yes** (8/8" in md
    assert "longer H is weaker (median return rises with H): **yes**" in md
    assert len(PAPER_LUNAR_PPO) == 7


def test_no_paper_section_for_other_agents(tmp_path) -> None:
    root = make_sweep(tmp_path / "s", results=_results("sac-hopper", "Hopper-v5", small=True), traces=False)
    md = report(root, n_boot=50).read_text()
    assert "Comparison with the paper" not in md and "Expected trends (from the paper)" in md


def test_two_agents_relative_units(tmp_path) -> None:
    other = _results("sac-hopper", "Hopper-v5", small=True)
    both = pd.concat([_results(small=True), other], ignore_index=True).assign(budget_units="relative")
    root = make_sweep(tmp_path / "s", results=both)
    md = report(root, n_boot=50).read_text()
    assert md.count("## ppo-LunarLanderContinuous-v3 on ") == 1 and md.count("## sac-hopper on Hopper-v5") == 1
    assert md.count("### Comparison with the paper") == 1  # only for the LunarLander PPO agent
    assert "budgets are not absolute" in md and "Budget units: relative — B and b are fractions" in md
    figs = {p.name for p in (root / "report" / "figures").glob("*.png")}
    assert "returns_sac-hopper__Hopper-v5.png" in figs and len(figs) == 4 + 3  # hopper has no traces
    cells = pd.read_csv(root / "report" / "tables" / "cells.csv", keep_default_na=False)
    assert len(cells) == 2 * len(_cells([4.0], [5]))


def test_cli_report(tmp_path, capsys) -> None:
    from robust_rl.cli import main

    root = make_sweep(tmp_path / "s", results=_results(small=True))
    assert main(["report", str(root)]) == 0
    assert capsys.readouterr().out.strip() == str(root / "report" / "report.md")
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_trend_checks_detect_violations() -> None:
    df = _results()
    flipped = df.assign(**{"return": np.where(df.attack == "las", 2 * NOMINAL.mean() - df["return"], df["return"])})
    verdict = trend_checks(cell_table(flipped, n_boot=20)).set_index("trend")["verdict"]
    assert verdict["LAS (ℓ2 temporal) < MAS, same spatial norm, B, H"] == "no"
    assert verdict["random ≤ nominal"] == "yes"


# ----------------------------------------------------------------------------------------- missing pieces


@pytest.mark.parametrize("kind", ["absent", "header-only", "no-columns"])
def test_missing_traces_still_reports(tmp_path, kind) -> None:
    root = make_sweep(tmp_path / "s", traces=False, results=_results(small=True))
    if kind == "header-only":
        _traces().iloc[:0].to_csv(root / "traces.csv", index=False)
    elif kind == "no-columns":  # what sweep writes when no cell was traced: pd.DataFrame([]).to_csv
        pd.DataFrame([]).to_csv(root / "traces.csv", index=False)
    md = report(root, n_boot=50).read_text()
    names = {p.name.split("_ppo")[0] for p in (root / "report" / "figures").glob("*.png")}
    assert names == {"returns", "las_minus_mas", "attack_mass"}
    assert "traces.csv absent or empty" in md and "figure skipped" in md


def test_bad_input_raises(tmp_path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        report(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="results.csv not found"):
        report(tmp_path / "empty")
    root = make_sweep(tmp_path / "cols", results=_results().drop(columns=["spent_l2"]))
    with pytest.raises(ValueError, match=r"missing column\(s\) \['spent_l2'\]"):
        report(root)
    bad = _results().astype({"return": object})
    bad.loc[5, "return"] = "oops"
    with pytest.raises(ValueError, match="column 'return' has a non-numeric value 'oops'"):
        report(make_sweep(tmp_path / "num", results=bad))
    root = make_sweep(tmp_path / "nonom", results=_results().query("attack != 'none'"))
    with pytest.raises(ValueError, match="no nominal"):
        report(root)
    assert not (root / "report" / "report.md").exists()


# ----------------------------------------------------------------------------------------- figures


def test_return_boxplots_layout() -> None:
    fig = figures.return_boxplots(_results())
    axes = fig.get_axes()
    assert len(axes) == 4  # 2 horizons x 2 budgets
    labels = [t.get_text() for t in axes[0].get_xticklabels()]
    assert labels[0] == "nominal" and labels[-1] == "LAS l2/l2" and len(labels) == 1 + 2 + 2 + 4
    assert {ax.get_title().split("  ")[0] for ax in axes} == {f"H = {h}, B = {b:g}" for h in HORIZONS for b in BUDGETS}


def test_default_cells_and_errors() -> None:
    cell = figures.pick_cell(_results())
    assert cell == {"attack": "las", "spatial": "l2", "temporal": "l2", "budget": 4.0, "horizon": 5}
    fig = figures.delta_norm_over_time(_traces())
    assert [ax.get_title().split(":")[0] for ax in fig.get_axes()] == ["LAS l2/l1", "LAS l2/l2"]
    short = figures.delta_norm_over_time(_traces(), t_max=10).get_axes()[0]
    assert short.get_title().startswith("LAS l2/l1: Σ reward 10.0")  # 10 steps of reward 1 shown
    mas = figures.attack_mass_per_dimension(_results(), attack="mas", spatial="l1", budget=3.0, dim_names=["a", "b"])
    assert mas.get_axes()[0].get_title() == "MAS l1, B = 3, H = 5: per episode"
    with pytest.raises(ValueError, match="no attacked rows match"):
        figures.attack_mass_per_dimension(_results(), budget=99.0)
    with pytest.raises(ValueError, match="no LAS rows"):
        figures.delta_norm_over_time(_traces().assign(attack="mas"))
    with pytest.raises(ValueError, match="several agent"):
        figures.return_boxplots(pd.concat([_results(), _results(agent="other")]))


def test_agents_side_by_side_ratios():
    import numpy as np
    import pandas as pd

    from robust_rl.report.compare import agents_side_by_side

    base = {"env_id": "E", "spatial": "l2", "temporal": "l2", "budget": 4.0, "horizon": 5, "spent_l2_mean": 1.0}
    cells = pd.DataFrame([
        {**base, "agent": "vanilla", "attack": "none", "spatial": "", "temporal": "", "budget": 0.0, "horizon": 0,
         "mean": 250.0, "degradation_mean": 0.0},
        {**base, "agent": "vanilla", "attack": "las", "mean": 50.0, "degradation_mean": -200.0},
        {**base, "agent": "hardened", "attack": "none", "spatial": "", "temporal": "", "budget": 0.0,
         "horizon": 0, "mean": 240.0, "degradation_mean": 0.0},
        {**base, "agent": "hardened", "attack": "las", "mean": 140.0, "degradation_mean": -100.0},
    ])
    side = agents_side_by_side(cells)
    las = side[side.attack == "las"].iloc[0]
    assert las["return ratio (2nd / 1st)"] == 140.0 / 50.0
    assert las["degradation ratio (2nd / 1st)"] == 0.5
    assert list(side.attack) == ["none", "las"]
    assert agents_side_by_side(cells[cells.agent == "vanilla"]).empty
    neg = cells.assign(mean=cells["mean"].where(cells.attack == "none", -10.0))
    assert np.isnan(agents_side_by_side(neg).query("attack == 'las'")["return ratio (2nd / 1st)"].iloc[0])


def test_tables_with_missing_values_render():
    import numpy as np
    import pandas as pd

    from robust_rl.report._document import Document

    doc = Document()
    doc.add("table", pd.DataFrame({"a": [1.5, np.nan], "b": ["x|y", None]}))
    md = doc.markdown()
    assert "| 1.5 | x\\|y |" in md and "| — | — |" in md
    assert "<table" in doc.html("t")


def test_cells_and_side_by_side_rows_follow_the_attack_order():
    """Every table lists the nominal run, then random, MAS, LAS, universal, plan; an unknown attack comes last."""
    from robust_rl.report.compare import agents_side_by_side

    attacks = ["zzz", "plan", "las", "none", "universal", "mas", "random"]
    want = ["none", "random", "mas", "las", "universal", "plan", "zzz"]
    cells = pd.DataFrame({"attack": attacks, "spatial": "l2", "temporal": ""})
    assert list(figures.sort_cells(cells)["attack"]) == want
    two = pd.DataFrame([{"agent": agent, "env_id": "E", "attack": a, "spatial": "l2", "temporal": "", "budget": 1.0,
                         "horizon": 1, "mean": 0.0, "degradation_mean": 0.0, "spent_l2_mean": 0.0}
                        for agent in ("a", "b") for a in attacks])
    assert list(agents_side_by_side(two)["attack"]) == want


# ----------------------------------------------------------------------------------------- the demo's presentation


def test_paper_table_shows_only_the_sweeps_cells_and_files_are_0644(tmp_path) -> None:
    """The paper comparison lists the cells this sweep has and names the others in a note (the CSV keeps all);
    the HTML has no raw ``_{...}`` subscripts; report files are written as normal files (0666 minus the umask)."""
    import os
    import stat

    root = make_sweep(tmp_path / "s", results=_results(small=True))  # B = 4, H = 5 only: no H = 10 cell
    md = report(root, n_boot=50).read_text()
    table = _md_table(md, "### Comparison with the paper")
    assert "not in this sweep" not in set(table["our cell"]) and "LAS l2/l2" in set(table["our cell"])
    assert "1 of the paper's 7 cells is not in this sweep" in md and "H = 10, B = 4: LAS l2/l2 (paper ≈ 55)" in md
    csv = pd.read_csv(root / "report" / "tables" / "paper_comparison.csv", keep_default_na=False)
    assert (csv["our cell"] == "not in this sweep").sum() == 1
    page = (root / "report" / "report.html").read_text()
    assert "_{" not in page and "δ_t" not in page and "LAS keeps the temporal norm" in page
    umask = os.umask(0)
    os.umask(umask)
    files = [p for p in (root / "report").rglob("*") if p.is_file()]
    assert files and all(stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask for p in files)


def test_las_minus_mas_lines_differ_in_colour_and_the_title_fits() -> None:
    from robust_rl.stats import las_minus_mas

    ablation = las_minus_mas(_results(small=True), n_boot=20)
    fig = figures.las_minus_mas_plot(ablation)
    from matplotlib.colors import to_hex

    ax = fig.axes[0]
    handles = ax.get_legend().legend_handles
    colours = {to_hex(h.lines[0].get_color() if hasattr(h, "lines") else h.get_color()) for h in handles}
    assert len(handles) == 2 and len(colours) == 2  # temporal l1 and l2 at H = 5: two colours, not one
    width_px = fig.get_size_inches()[0] * fig.dpi
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= width_px  # not clipped at either side


def test_delta_norm_panels_span_their_own_episodes() -> None:
    tr = _traces()
    short = tr[(tr["temporal"] == "l1") | (tr["t"] < 12)]  # the l2 episode ends (crashes) at t = 11
    fig = figures.delta_norm_over_time(short)
    (l1, l2) = fig.axes[:2]
    assert l1.get_xlim()[1] == pytest.approx(29.5) and l2.get_xlim()[1] == pytest.approx(11.5)
    assert "over 12 steps" in l2.get_title() and "over 30 steps" in l1.get_title()
