"""``robust-rl`` command line. Thin: every subcommand is one library call.

Exit codes: 0 success; 2 bad input (one line on stderr naming the value and the fix, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    """Bad command-line input; printed as one line, exit code 2."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's own convention too)
        self.exit(EXIT_BAD_INPUT, f"robust-rl: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="robust-rl", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    a = sub.add_parser("attack", help="evaluate one agent under one attack")
    a.add_argument("--agent", required=True, help="path to an SB3 .zip, or zoo:NAME (see `robust-rl zoo list`)")
    a.add_argument("--algo", default=None, help="algorithm of the .zip (ppo, a2c, sac, td3, ddpg, ddqn); "
                   "guessed from the file when omitted")
    a.add_argument("--env", required=True, help="gymnasium env id, e.g. LunarLanderContinuous-v3")
    a.add_argument("--attack", default="las", help="none | random | mas | las")
    a.add_argument("--budget", type=_float, default=None,
                   help="LAS: window budget B; random/MAS: per-step budget b (default B/H when --horizon is set)")
    a.add_argument("--horizon", type=_positive_int, default=None, help="LAS look-ahead window H (default 5)")
    a.add_argument("--spatial", default="l2", help="norm across action dimensions: l1 | l2 | linf")
    a.add_argument("--temporal", default="l2", help="LAS norm across steps: l1 | l2")
    a.add_argument("--relative", action="store_true",
                   help="budget is a fraction of the action box's diameter in the spatial norm")
    a.add_argument("--steps", type=_positive_int, default=None, help="gradient steps K per attacked state")
    a.add_argument("--step-size", type=_float, default=None, help="gradient step size eta")
    a.add_argument("--stochastic", action="store_true", help="sample nominal actions (default: deterministic)")
    a.add_argument("--episodes", type=_positive_int, default=10)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--json", default=None, metavar="FILE", help="write the result as JSON")
    a.add_argument("--no-progress", action="store_true")

    s = sub.add_parser("sweep", help="run a benchmark grid (resumable)")
    s.add_argument("grid", help="eval/GRID.yaml")
    s.add_argument("--out", required=True, help="results folder (rerun to resume)")
    s.add_argument("--workers", type=_positive_int, default=1)
    s.add_argument("--backend", default="local", choices=["local", "ray"])
    s.add_argument("--no-progress", action="store_true")

    r = sub.add_parser("report", help="tables and figures from a sweep's results")
    r.add_argument("dir", help="a sweep's --out folder")

    t = sub.add_parser("train", help="train an agent from a recipe (resumable)")
    t.add_argument("recipe", help="train/<algo>.yaml")
    t.add_argument("--env", required=True, help="gymnasium env id (a key of the recipe, or its default:)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--timesteps", type=_positive_int, default=None, help="override the recipe's n_timesteps")
    t.add_argument("--out", default="runs", help="parent folder of the run folder")
    t.add_argument("--name", default=None, help="run folder name (default <algo>-<env>-s<seed>)")
    t.add_argument("--tensorboard", default=None, metavar="DIR", help="TensorBoard log folder")
    t.add_argument("--init-from", default=None, metavar="ZIP", help="start from this model (fine-tuning)")
    t.add_argument("--adversary", default=None, help="in-loop attack: random | mas | las")
    t.add_argument("--adv-budget", type=_float, default=None)
    t.add_argument("--adv-horizon", type=_positive_int, default=None)
    t.add_argument("--adv-prob", type=_float, default=None, help="fraction of episodes attacked")
    t.add_argument("--cpu-budget", type=_float, default=None, metavar="SECONDS",
                   help="stop after this many CPU seconds of the training process (saved as the final model)")
    t.add_argument("--threads", type=_positive_int, default=1, help="torch threads")
    t.add_argument("--no-progress", action="store_true")

    z = sub.add_parser("zoo", help="the shipped pretrained agents")
    zsub = z.add_subparsers(dest="zoo_command", required=True, parser_class=_Parser)
    zl = zsub.add_parser("list", help="list zoo agents")
    zl.add_argument("--markdown", action="store_true", help="print a Markdown table")
    za = zsub.add_parser("add", help="evaluate a finished run (100 fixed-seed episodes) and publish it in the zoo")
    za.add_argument("run", help="a run folder written by `robust-rl train`")
    za.add_argument("--name", required=True, help="zoo name, e.g. ppo-LunarLanderContinuous-v3")
    za.add_argument("--episodes", type=_positive_int, default=100)
    za.add_argument("--seed", type=int, default=0)
    za.add_argument("--target", type=_float, default=None, help="the return this agent is meant to reach")
    za.add_argument("--notes", default="")
    zc = zsub.add_parser("check", help="compare a reproduction run with a zoo agent (weights; returns on its seeds)")
    zc.add_argument("run", help="a run folder written by `robust-rl train` (e.g. with the card's command)")
    zc.add_argument("--name", required=True, help="the zoo agent it reproduces, e.g. ppo-LunarLanderContinuous-v3")
    zc.add_argument("--episodes", type=_positive_int, default=None, help="episodes to compare (default: all)")
    zc.add_argument("--json", default=None, metavar="FILE", help="also write the comparison as JSON")
    return p


def _cmd_train(args) -> int:
    from robust_rl.train.runner import train

    adversary = None
    if args.adversary:
        adversary = {"attack": args.adversary}
        for key, value in (("budget", args.adv_budget), ("horizon", args.adv_horizon), ("prob", args.adv_prob)):
            if value is not None:
                adversary[key] = value
    run = train(args.recipe, args.env, seed=args.seed, timesteps=args.timesteps, out=args.out, name=args.name,
                tensorboard=args.tensorboard, adversary=adversary, init_from=args.init_from, cpu_budget=args.cpu_budget,
                progress=not args.no_progress, threads=args.threads)
    print(run)
    return 0


def _dispatch(args) -> int:
    if args.command == "train":
        return _cmd_train(args)
    from robust_rl import _cli_commands

    return _cli_commands.dispatch(args)


def _sigterm_as_interrupt():
    """SIGTERM (kill, a scheduler's preemption) unwinds like Ctrl-C: worker pools are stopped and the
    "rerun to resume" message is printed; work already saved stays saved. Returns the previous handler."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # pragma: no cover - not the main interpreter
        return None


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, one line already printed)
        return int(exc.code or 0)
    previous = _sigterm_as_interrupt()
    try:
        return _dispatch(args)
    except (ValueError, FileNotFoundError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"robust-rl: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("robust-rl: interrupted (finished work is saved; rerun the same command to resume)",
              file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
