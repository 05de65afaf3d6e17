"""``robust-rl report``: tables and figures from a sweep's results, then a short console summary (median return
per cell, the report's paths)."""

from __future__ import annotations

from pathlib import Path

from robust_rl.attacks.order import attack_rank
from robust_rl.cli._common import positive_int


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="tables and figures from a sweep's results")
    r.add_argument("dir", help="a sweep's --out folder")
    r.add_argument("--video", action="store_true", help="also film each agent's worst attacked episode (nominal "
                   "beside attacked, δ per actuator) as a GIF in the report; needs pip install 'robust-rl[video]'")
    r.add_argument("--video-steps", type=positive_int, default=300, help="at most this many steps per video")
    r.add_argument("--quiet", action="store_true", help="no summary table on stderr (stdout is the report's path)")
    r.set_defaults(func=run)


def run(args) -> int:
    from robust_rl.report.report import report

    path = report(args.dir, video=args.video, video_steps=args.video_steps)
    if not args.quiet:  # the summary is for people (stderr); stdout stays the report's path, for scripts
        print_summary(Path(path).parent)
    print(path)
    return 0


def print_summary(out: Path) -> None:
    """On stderr: the cells' median returns (from the report's tables/cells.csv) and the HTML report's path."""
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    cells = pd.read_csv(out / "tables" / "cells.csv", keep_default_na=False)
    several = cells[["agent", "env_id"]].drop_duplicates().shape[0] > 1
    caption = f"{int(cells['n'].max())} episodes a cell; Δ = mean attacked − nominal return over the same seeds"
    per_step = cells[cells["attack"].isin(["random", "mas"])]
    if len(per_step) and (per_step["step_budget"] != per_step["budget"]).any():
        caption += "; random/MAS spend b = B/H per step"
    table = Table(title="Median return per cell", caption=caption)
    for col in (["agent"] if several else []) + ["attack", "B", "H", "median", "IQR", "Δ mean"]:
        table.add_column(col, justify="left" if col in ("agent", "attack") else "right")
    cells = cells.assign(_o=cells["attack"].map(attack_rank)).sort_values(
        ["agent", "env_id", "_o", "label", "budget", "horizon"], kind="stable")
    for _, c in cells.iterrows():
        nominal = c["attack"] == "none"
        row = [str(c["agent"])] if several else []
        row += ["nominal" if nominal else str(c["label"]), "" if nominal else f"{c['budget']:g}",
                "" if nominal else str(int(c["horizon"])), f"{c['median']:.1f}", f"{c['iqr']:.1f}",
                "" if nominal else f"{c['degradation_mean']:+.1f}"]
        table.add_row(*row)
    con = Console(stderr=True)
    con.print(table)
    name = cells["agent"].iloc[0] if len(cells) else ""
    if not several and name:
        con.print(f"agent: {name} on {cells['env_id'].iloc[0]}")
    html = (out / "report.html").resolve()
    try:
        html = html.relative_to(Path.cwd().resolve())  # short when inside the current folder, else absolute
    except ValueError:
        pass
    con.print(f"HTML report: {html}", soft_wrap=True, highlight=False)
