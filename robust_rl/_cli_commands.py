"""Implementations of the ``robust-rl`` subcommands other than ``train`` (imported lazily by ``cli``)."""

from __future__ import annotations

import math
import sys

from robust_rl.attacks.projections import norm_order


def _console():
    from rich.console import Console

    return Console(stderr=False)


def _attack_from_args(args):
    from robust_rl.attacks import ATTACK_NAMES, make_attack
    from robust_rl.attacks.base import check_budget

    name = args.attack.lower()
    if name not in ATTACK_NAMES:
        raise ValueError(f"unknown attack {args.attack!r}; use one of {', '.join(ATTACK_NAMES)}")
    for flag, value in (("--spatial", args.spatial), ("--temporal", args.temporal)):
        try:
            norm_order(value)
        except ValueError:
            raise ValueError(f"{flag}: unsupported norm {value!r}; use l1, l2 (or linf for --spatial)") from None
    if norm_order(args.temporal) == math.inf:
        raise ValueError(f"--temporal: unsupported norm {args.temporal!r}; use l1 or l2")
    if name == "none":
        return None
    if args.budget is None:
        raise ValueError(f"--attack {name} needs --budget (e.g. --budget 4)")
    check_budget(args.budget, "--budget")
    kwargs = {"seed": args.seed, "relative": args.relative}
    if args.steps is not None:
        kwargs["steps"] = args.steps
    if args.step_size is not None:
        kwargs["step_size"] = check_budget(args.step_size, "--step-size")
    return make_attack(name, budget=args.budget, horizon=args.horizon, spatial=args.spatial, temporal=args.temporal,
                       **kwargs)


def cmd_attack(args) -> int:
    from robust_rl.agents import load_agent
    from robust_rl.envs import check_env_id
    from robust_rl.eval import evaluate

    check_env_id(args.env)
    attack = _attack_from_args(args)
    victim = load_agent(args.agent, args.algo)
    result = evaluate(victim, args.env, attack, episodes=args.episodes, seed=args.seed,
                      deterministic=not args.stochastic, progress=not args.no_progress,
                      agent_name=str(args.agent))
    if args.json:
        result.to_json(args.json)
    _print_result(result)
    return 0


def _print_result(result) -> None:
    from rich.table import Table

    cfg = result.config
    att = cfg["attack"]
    title = f"{cfg['agent']} on {cfg['env_id']} — {att['attack']}"
    if att["attack"] != "none":
        bits = [f"{'B' if att['attack'] == 'las' else 'b'}={att['budget']:g}", f"spatial={att['spatial']}"]
        if att["attack"] == "las":
            bits += [f"H={att['horizon']}", f"temporal={att['temporal']}"]
        title += " (" + ", ".join(bits) + f", {cfg['budget_units']} units)"
    table = Table(title=title, caption=f"{cfg['episodes']} episodes, seed {cfg['seed']}, "
                  f"{'deterministic' if cfg['deterministic'] else 'stochastic'} nominal actions, "
                  f"{cfg['wall_s']:.1f} s")
    for col in ("episode", "seed", "return", "length", "spent ℓ1", "spent ℓ2", "max window", "clip loss"):
        table.add_column(col, justify="right")
    for r in result.records:
        table.add_row(str(r["episode"]), str(r["seed"]), f"{r['return']:.1f}", str(r["length"]),
                      f"{r['spent_l1']:.2f}", f"{r['spent_l2']:.2f}", f"{r['max_window_norm']:.3f}",
                      f"{r['clip_loss']:.2f}")
    s = result.summary()
    table.add_section()
    table.add_row("mean", "", f"{s['mean']:.1f}", f"{s['mean_length']:.0f}", f"{s['spent_l1']:.2f}",
                  f"{s['spent_l2']:.2f}", "", "")
    table.add_row("median", "", f"{s['median']:.1f}", "", "", "", "", "")
    _console().print(table)


def cmd_zoo(args) -> int:
    from robust_rl.agents.zoo import list_zoo

    if args.zoo_command == "add":
        from robust_rl.agents.zoo_card import add_to_zoo

        dest = add_to_zoo(args.run, args.name, episodes=args.episodes, seed=args.seed, target=args.target,
                          notes=args.notes, progress=True)
        card = __import__("json").loads((dest / "card.json").read_text())
        print(f"zoo:{args.name}: {card['mean_return']:.1f} ± {card['std_return']:.1f} over {card['episodes']} "
              f"episodes -> {dest}")
        return 0

    if args.zoo_command == "check":
        import json

        from robust_rl.agents.zoo_card import check_run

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
            from pathlib import Path

            from robust_rl.eval._document import atomic_write

            atomic_write(Path(args.json), json.dumps(res, indent=1) + "\n")
        return 0

    cards = list_zoo()
    cols = ("name", "algo", "env_id", "timesteps", "mean_return", "std_return", "episodes", "target", "wall_s")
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
    from rich.table import Table

    table = Table(title="robust_rl zoo (load with zoo:<name>)")
    for col in cols:
        table.add_column(col)
    for c in cards:
        table.add_row(*[(f"{c[k]:.1f}" if isinstance(c.get(k), float) else str(c.get(k, ""))) for k in cols])
    _console().print(table)
    return 0


def cmd_sweep(args) -> int:
    from robust_rl.eval.sweep import sweep

    out = sweep(args.grid, args.out, workers=args.workers, backend=args.backend, progress=not args.no_progress)
    print(out)
    return 0


def cmd_report(args) -> int:
    from robust_rl.eval.report import report

    path = report(args.dir)
    print(path)
    return 0


def dispatch(args) -> int:
    handlers = {"attack": cmd_attack, "zoo": cmd_zoo, "sweep": cmd_sweep, "report": cmd_report}
    handler = handlers.get(args.command)
    if handler is None:  # pragma: no cover - argparse prevents it
        print(f"robust-rl: unknown command {args.command!r}", file=sys.stderr)
        return 2
    return handler(args)
