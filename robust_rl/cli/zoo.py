"""``robust-rl zoo``: list, add and check the shipped pretrained agents."""

from __future__ import annotations

import json

from robust_rl.cli._common import Parser, console, number, positive_int
from robust_rl.io import atomic_write


def add_parser(sub) -> None:
    z = sub.add_parser("zoo", help="the shipped pretrained agents")
    zsub = z.add_subparsers(dest="zoo_command", required=True, parser_class=Parser)
    zl = zsub.add_parser("list", help="list zoo agents")
    zl.add_argument("--markdown", action="store_true", help="print a Markdown table")
    za = zsub.add_parser("add", help="evaluate a finished run (100 fixed-seed episodes) and publish it in the zoo")
    za.add_argument("run", help="a run folder written by `robust-rl train`")
    za.add_argument("--name", required=True, help="zoo name, e.g. ppo-LunarLanderContinuous-v3")
    za.add_argument("--episodes", type=positive_int, default=100)
    za.add_argument("--seed", type=int, default=0)
    za.add_argument("--target", type=number, default=None, help="the return this agent is meant to reach")
    za.add_argument("--notes", default="")
    zc = zsub.add_parser("check", help="compare a reproduction run with a zoo agent (weights; returns on its seeds)")
    zc.add_argument("run", help="a run folder written by `robust-rl train` (e.g. with the card's command)")
    zc.add_argument("--name", required=True, help="the zoo agent it reproduces, e.g. ppo-LunarLanderContinuous-v3")
    zc.add_argument("--episodes", type=positive_int, default=None, help="episodes to compare (default: all)")
    zc.add_argument("--json", default=None, metavar="FILE", help="also write the comparison as JSON")
    z.set_defaults(func=run)


def run(args) -> int:
    if args.zoo_command == "add":
        return _add(args)
    if args.zoo_command == "check":
        return _check(args)
    return _list(args)


def _add(args) -> int:
    from robust_rl.train.cards import add_to_zoo

    dest = add_to_zoo(args.run, args.name, episodes=args.episodes, seed=args.seed, target=args.target,
                      notes=args.notes, progress=True)
    card = json.loads((dest / "card.json").read_text())
    print(f"zoo:{args.name}: {card['mean_return']:.1f} ± {card['std_return']:.1f} over {card['episodes']} "
          f"episodes -> {dest}")
    return 0


def _check(args) -> int:
    from robust_rl.train.cards import check_run

    res = check_run(args.run, args.name, episodes=args.episodes, progress=True)
    low, high = res["difference_ci95"]
    vn = res["vecnormalize_identical"]
    print(f"{res['run']} vs zoo:{args.name}: {res['verdict']}")
    print(f"  weights identical: {res['weights_identical']} (max |diff| {res['max_abs_weight_diff']:.3g}); "
          f"VecNormalize identical: {'n/a (not used)' if vn is None else vn}")
    print(f"  return over {res['episodes']} episodes (card's seeds): {res['mean_return']:.1f} vs "
          f"{res['zoo_mean_return']:.1f}; paired difference {res['mean_difference']:+.1f} "
          f"(95% CI {low:+.1f} .. {high:+.1f})")
    if args.json:
        atomic_write(args.json, json.dumps(res, indent=1) + "\n")
    return 0


def _list(args) -> int:
    from robust_rl.agents.zoo import list_zoo

    cards = list_zoo()
    if args.markdown:
        print("| agent | algo | env | timesteps | return (mean ± std) | episodes | target | train time |")
        print("|---|---|---|---:|---:|---:|---:|---:|")
        for c in cards:
            wall, target = c.get("wall_s"), c.get("target")
            target_text = "—" if target is None else f"≥ {target:g}"
            wall_text = "" if wall is None else f"{wall / 60:.0f} min"
            print(f"| `zoo:{c.get('name')}` | {c.get('algo', '')} | {c.get('env_id', '')} | "
                  f"{c.get('timesteps', 0):,} | {c.get('mean_return', float('nan')):.1f} ± "
                  f"{c.get('std_return', float('nan')):.1f} | {c.get('episodes', '')} | {target_text} | {wall_text} |")
        return 0
    from robust_rl.cli._tables import fit_table

    def num(value, fmt: str) -> str:
        return format(value, fmt) if isinstance(value, (int, float)) and not isinstance(value, bool) else ""

    columns = [
        ("name", [str(c.get("name", "")) for c in cards], "whole"),
        ("algo", [str(c.get("algo", "")) for c in cards]),
        ("env_id", [str(c.get("env_id", "")) for c in cards], "whole"),
        ("return (mean ± std)", [f"{num(c.get('mean_return'), '.1f')} ± {num(c.get('std_return'), '.1f')}"
                                 for c in cards]),
        ("timesteps", [num(c.get("timesteps"), ",") for c in cards]),
        ("episodes", [num(c.get("episodes"), "d") for c in cards]),
        ("target", ["—" if c.get("target") is None else f"≥ {num(c.get('target'), 'g')}" for c in cards]),
        ("train time", [num((c.get("wall_s") or 0) / 60, ".0f") + " min" if c.get("wall_s") else "" for c in cards]),
    ]
    table, cells = fit_table("robust_rl zoo (load with zoo:<name>)", "", columns,
                             optional=("train time", "target", "episodes", "timesteps", "algo"), more="--markdown")
    for row in zip(*cells):
        table.add_row(*row)
    console().print(table)
    return 0
