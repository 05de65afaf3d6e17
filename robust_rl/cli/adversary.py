"""``robust-rl adversary train``: train a learned δ-adversary (PPO on AdversaryEnv) against a frozen agent."""

from __future__ import annotations

import shlex
import sys

from robust_rl.cli._common import number, positive_int
from robust_rl.errors import UserError

DEFAULT_THREAT = "action-l2l2-h5"


def add_parser(sub) -> None:
    a = sub.add_parser("adversary", help="train a learned action-space adversary against a frozen agent")
    asub = a.add_subparsers(dest="adversary_command", required=True, parser_class=type(a))
    t = asub.add_parser("train", help="PPO on the attacker's MDP; writes DIR/adversary.zip and DIR/card.json")
    t.add_argument("--victim", required=True, help="the frozen agent: path to an SB3 .zip, or zoo:NAME")
    t.add_argument("--algo", default=None, help="algorithm of the victim's .zip (guessed when omitted)")
    t.add_argument("--env", required=True, help="gymnasium env id, e.g. Hopper-v5")
    t.add_argument("--budget", type=number, nargs="+", default=None,
                   help="window budget B; several values train one budget-conditioned adversary for all of them "
                   "(default: the env's grid in the threat model, --threat)")
    t.add_argument("--threat", default=None, help=f"threat-model file or name for the default budget grid, norms "
                   f"and horizon (default {DEFAULT_THREAT} when it exists)")
    t.add_argument("--horizon", type=positive_int, default=None, help="window H (default 5 or the threat model's)")
    t.add_argument("--spatial", default=None, help="norm across action dimensions: l1 | l2 | linf (default l2)")
    t.add_argument("--temporal", default=None, help="norm across the steps of a window: l1 | l2 (default l2)")
    t.add_argument("--per-step", action="store_true", help="per-step cap b = --budget instead of a window budget")
    t.add_argument("--timesteps", type=positive_int, default=300_000, help="PPO env steps (default 300000)")
    t.add_argument("--n-envs", type=positive_int, default=4, help="parallel AdversaryEnv copies (default 4)")
    t.add_argument("--init-candidates", type=int, default=16,
                   help="constant-δ candidates searched to initialise the policy mean (0: off; default 16)")
    t.add_argument("--init", choices=("constant", "per-budget", "plan"), default="per-budget",
                   help="per-budget (default): start PPO from the best constant δ at each budget of the grid, "
                        "cloned into the budget-conditioned policy; constant: from one best constant for every "
                        "budget (the leaderboard's protocol 3); plan: the constant plus "
                        "behaviour cloning of the planning attack on training episodes (costs plan's episodes "
                        "first; measured no stronger on HalfCheetah and Walker2d)")
    t.add_argument("--distill-episodes", type=positive_int, default=2,
                   help="with --init plan: planner episodes per budget to clone (default 2)")
    t.add_argument("--seed", type=int, default=0, help="training seed (episode seeds are disjoint from evaluation's)")
    t.add_argument("--out", required=True, help="output folder")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=run)
    s = asub.add_parser("select", help="make DIR's adversary the best of its checkpoints on training seeds "
                        "(done by train; for folders trained before it)")
    s.add_argument("--victim", required=True, help="the frozen agent the adversary was trained against")
    s.add_argument("--algo", default=None)
    s.add_argument("--out", required=True, help="the adversary folder")
    s.add_argument("--episodes", type=positive_int, default=4, help="training episodes per budget (default 4)")
    s.add_argument("--pooled", action="store_true",
                   help="one checkpoint for the whole grid (the protocol's selection) instead of the best per budget")
    s.add_argument("--seed", type=int, default=0, help="the training seed")
    s.set_defaults(func=run_select)


def run_select(args) -> int:
    from robust_rl.agents import load_agent
    from robust_rl.attacks.learned import read_card
    from robust_rl.train.adversary import add_selection

    read_card(args.out)
    card = add_selection(args.out, load_agent(args.victim, args.algo), episodes=args.episodes, seed=args.seed,
                         per_budget=not args.pooled)
    sel = card["selection"]
    print(f"chose {sel['chosen']} (victim return on training seeds: {sel['victim_return_on_training_seeds']})")
    if sel.get("per_budget"):
        print("per budget: " + ", ".join(f"B={b}: {v['chosen']} ({v['victim_return_on_training_seeds'][v['chosen']]:g})"
                                        for b, v in sel["per_budget"].items()))
    return 0


def _threat(args):
    try:
        from robust_rl.attacks.threat import load_threat
    except ImportError:
        if args.threat:
            raise UserError("--threat needs robust_rl.attacks.threat, which is not available; pass --budget") from None
        return None
    if args.threat:
        return load_threat(args.threat)
    try:
        return load_threat(DEFAULT_THREAT)
    except (UserError, OSError):
        return None


def run(args) -> int:
    from robust_rl.agents import load_agent
    from robust_rl.attacks.projections import norm_name
    from robust_rl.envs import check_env_id
    from robust_rl.train.adversary import train_adversary

    check_env_id(args.env)
    threat = _threat(args) if (args.budget is None or args.threat) else None
    budgets = args.budget
    if budgets is None:
        if threat is None:
            raise UserError(f"no budget: pass --budget B (or several), or --threat FILE with a grid for {args.env}")
        budgets = threat.budgets_for(args.env)
    for b in budgets:
        if not b >= 0 or b == float("inf"):
            raise UserError(f"--budget must be finite and >= 0, got {b}")
    spatial = args.spatial or (threat.spatial if threat else "l2")
    temporal = args.temporal or (threat.temporal if threat else "l2")
    horizon = args.horizon or (threat.horizon if threat else 5)
    for flag, value in (("--spatial", spatial), ("--temporal", temporal)):
        try:
            norm_name(value)
        except UserError:
            raise UserError(f"{flag}: unsupported norm {value!r}; use l1 or l2 (or linf for --spatial)") from None
    if norm_name(temporal) == "linf":
        raise UserError(f"--temporal: unsupported norm {temporal!r}; use l1 or l2")
    victim = load_agent(args.victim, args.algo)
    command = "robust-rl " + " ".join(shlex.quote(x) for x in sys.argv[1:]) if sys.argv[1:2] == ["adversary"] \
        else "robust-rl adversary train " + _describe(args, budgets)
    out = train_adversary(victim, args.env, budgets=tuple(budgets), horizon=horizon, spatial=spatial,
                          temporal=temporal, timesteps=args.timesteps, seed=args.seed, out=args.out,
                          progress=not args.no_progress, per_step=args.per_step, n_envs=args.n_envs,
                          init_candidates=max(0, args.init_candidates), command=command,
                          victim_name=str(args.victim), init=args.init,
                          distill_episodes=args.distill_episodes)
    print(f"adversary written to {out / 'adversary.zip'} (card: {out / 'card.json'})")
    return 0


def _describe(args, budgets) -> str:
    return (f"--victim {args.victim} --env {args.env} --budget {' '.join(f'{b:g}' for b in budgets)} "
            f"--timesteps {args.timesteps} --seed {args.seed} --out {args.out}")
