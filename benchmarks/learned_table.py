"""Markdown tables of ``benchmarks/learned_gamma.py`` results: a retrained adversary against the entry's attacks.

    python benchmarks/learned_table.py results/attacks-*/learned-gamma/*.json [--key 0.99/300000]

One table per (file, key): per budget, this adversary's mean return on the entry's 20 attack seeds, the entry's
own learned, MAS, LAS and plan means on the same seeds, and the paired differences with their 95% bootstrap CI
(✓: this adversary significantly lower). Above each table: the training's CPU and wall time, the checkpoint the
selection chose and, for cloned starts, the cloning's fit.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _diff(v: dict) -> str:
    lo, hi = v["ci95"]
    return f"{v['diff']:+.0f} [{lo:+.0f}, {hi:+.0f}]" + (" ✓" if hi < 0 else " ✗" if lo > 0 else "")


def table(path: str | Path, key: str) -> str:
    row = json.loads(Path(path).read_text())[key]
    t = row["train"]
    head = [f"**{Path(path).stem}, `{key}`** — training {t['cpu_s']:.0f} CPU-s ({t['cpu_s'] / 60:.1f} CPU-min), "
            f"{t['wall_s']:.0f} s wall; selection chose `{t.get('selection')}`."]
    d = t.get("distill")
    if d and "behaviour_cloning" in d:
        bc = d["behaviour_cloning"]
        head.append(f"Cloned start: {d['demos']['steps']} samples, mean squared error {bc['mse_before']['holdout']} → "
                    f"{bc['mse_after']['holdout']} held out.")
    lines = ["", " ".join(head), "", "| B | this | entry's learned | MAS | LAS | plan | this − MAS | this − LAS |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for b, cell in row["budgets"].items():
        v = cell["vs"]
        lines.append(f"| {b} | {cell['mean']:.0f} | {v['learned']['mean']:.0f} | {v['mas']['mean']:.0f} | "
                     f"{v['las']['mean']:.0f} | {v['plan']['mean']:.0f} | {_diff(v['mas'])} | {_diff(v['las'])} |")
    w = row.get("worst_with_this")
    if w:
        cells = ", ".join(f"B = {b}: {w['entry_per_budget_mean'][b]:.0f} → {m:.0f} ({w['seeds_won'][b]} seeds)"
                          for b, m in w["per_budget_mean"].items())
        lines += ["", f"The entry's per-seed worst case with this adversary added: {cells}; robust AUC "
                      f"{w['entry_robust_auc']['mean']:.3f} → {w['robust_auc']['mean']:.3f}."]
    return "\n".join(lines)


def steps_table(folders) -> str:
    """Strength vs training steps from adversary folders' cards: the selection's score of every checkpoint
    (the victim's mean return on its training seeds, 2 episodes per budget of the grid; lower = stronger)."""
    cards = [(Path(f).name, json.loads((Path(f) / "card.json").read_text())) for f in folders]
    marks = sorted({c["path"] for _, card in cards for c in card["checkpoints"]},
                   key=lambda p: (not p.endswith("constant"), int(p.rsplit("_", 1)[1]) if "step_" in p else -1))
    names = [m.split("/")[-1].replace("step_", "") for m in marks]
    lines = ["| victim | " + " | ".join(names) + " | chosen | chosen per budget |",
             "|---|" + "---:|" * len(names) + "---|---|"]
    for name, card in cards:
        scores = card["selection"]["victim_return_on_training_seeds"]
        cells = [f"{scores[m]:.0f}" if m in scores else "" for m in marks]
        per = card["selection"].get("per_budget") or {}
        routed = ", ".join(f"{b}: {v['chosen'].split('/')[-1]}" for b, v in per.items())
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {card['selection']['chosen'].split('/')[-1]} | "
                     f"{routed} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="*")
    p.add_argument("--steps", nargs="+", default=None, metavar="FOLDER",
                   help="instead: strength vs training steps from these adversary folders' cards")
    p.add_argument("--key", action="append", default=None, help="only these keys (default: every key with MAS)")
    args = p.parse_args(argv)
    if args.steps:
        print(steps_table(args.steps))
        return 0
    for f in args.files:
        for key, row in json.loads(Path(f).read_text()).items():
            if (args.key and key not in args.key) or not all("mas" in c["vs"] for c in row["budgets"].values()):
                continue
            print(table(f, key))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
