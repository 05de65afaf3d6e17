"""``robust-rl attack``: evaluate one agent under one attack."""

from __future__ import annotations

import math

from robust_rl.attacks.projections import norm_order
from robust_rl.cli._common import console, episodes_int, horizon_int, number, positive_int
from robust_rl.cli._suite import run_suite
from robust_rl.cli._tables import print_result


def add_parser(sub) -> None:
    a = sub.add_parser("attack", help="evaluate one agent under one attack")
    a.add_argument("--agent", required=True, help="an SB3 .zip, an rl-zoo run folder (logs/ALGO/ENV_N/), a Hub "
                   "folder (ALGO-ENV.zip with config.yml, vec_normalize.pkl), or zoo:NAME (see `robust-rl zoo list`)")
    a.add_argument("--algo", default=None, help="algorithm of the .zip (ppo, a2c, sac, td3, ddpg, ddqn); "
                   "read from the agent's folder or guessed from the file when omitted")
    a.add_argument("--env", default=None, help="gymnasium env id, e.g. LunarLanderContinuous-v3 (required unless "
                   "the agent's folder names it)")
    a.add_argument("--best", action="store_true", help="rl-zoo run folder: attack best_model.zip instead of ENV.zip")
    a.add_argument("--attack", default="las", help="none | random | mas | las | universal | plan | learned | worst "
                   "(worst: every attack of the threat's suite on the same seeds, the per-seed minimum)")
    a.add_argument("--threat", default=None, metavar="FILE",
                   help="threat model (attacks/<name>.yaml or a path): its norms, H and suite options; --budget "
                   "is then the window budget B of every attack (random/MAS: the threat's per-step cap)")
    a.add_argument("--budget", type=number, default=None,
                   help="LAS: window budget B; random/MAS: per-step budget b (default B/H when --horizon is set)")
    a.add_argument("--horizon", type=horizon_int, default=None, help="LAS look-ahead window H (default 5)")
    a.add_argument("--spatial", default=None, help="norm across action dimensions: l1 | l2 | linf (default l2)")
    a.add_argument("--temporal", default=None, help="LAS norm across steps: l1 | l2 (default l2)")
    a.add_argument("--relative", action="store_true",
                   help="budget is a fraction of the action box's diameter in the spatial norm")
    a.add_argument("--steps", type=positive_int, default=None, help="gradient steps K per attacked state")
    a.add_argument("--step-size", type=number, default=None, help="gradient step size eta")
    a.add_argument("--candidates", type=positive_int, default=None,
                   help="--attack plan: random candidate sequences per CEM round (default 4)")
    a.add_argument("--iterations", type=positive_int, default=None,
                   help="--attack plan: CEM rounds per real step (default 1)")
    a.add_argument("--tail", type=int, default=None,
                   help="--attack plan: rollout steps after the window, the pattern continued (default 30)")
    a.add_argument("--adversary", default=None, metavar="PATH",
                   help="--attack learned: adversary folder (or its zip) from `robust-rl adversary train`")
    a.add_argument("--stochastic", action="store_true", help="sample nominal actions (default: deterministic)")
    a.add_argument("--episodes", type=episodes_int, default=10)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--json", default=None, metavar="FILE", help="write the result as JSON")
    a.add_argument("--no-progress", action="store_true")
    a.add_argument("--video", default=None, metavar="DIR", help="also film the worst attacked episode beside the "
                   "nominal one on its seed (MP4 + GIF, δ per actuator as bars); needs pip install 'robust-rl[video]'")
    a.add_argument("--video-steps", type=positive_int, default=None, help="--video: at most this many steps")
    a.add_argument("--video-size", type=positive_int, default=200, help="--video: rows of each half (default 200)")
    a.set_defaults(func=run)


def attack_from_args(args):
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
    if name == "plan":
        for opt in ("candidates", "iterations", "tail"):
            if getattr(args, opt, None) is not None:
                kwargs[opt] = getattr(args, opt)
    if name == "learned":
        if not getattr(args, "adversary", None):
            raise ValueError("--attack learned needs --adversary PATH (folder or zip from `robust-rl adversary train`)")
        kwargs = {"seed": args.seed, "relative": args.relative, "adversary": args.adversary, "env_id": args.env}
    return make_attack(name, budget=args.budget, horizon=args.horizon, spatial=args.spatial, temporal=args.temporal,
                       **kwargs)


def run(args) -> int:
    from robust_rl.agents import load_agent
    from robust_rl.envs import check_env_id
    from robust_rl.eval import evaluate

    if getattr(args, "video", None) and (getattr(args, "threat", None) or args.attack.lower() in (
            "none", "worst", "universal")):
        raise ValueError(f"--video films one attack beside the nominal run: use --attack random, mas, las, plan or "
                         f"learned without --threat (got --attack {args.attack})")
    _check_json_path(getattr(args, "json", None))
    victim = load_agent(args.agent, args.algo, env_id=args.env, best=args.best)
    args.env = args.env or victim.env_id
    if args.env is None:
        raise ValueError(f"--env is required: {args.agent!r} does not name its env (e.g. --env Hopper-v5)")
    check_env_id(args.env)
    if getattr(args, "threat", None) or args.attack.lower() in ("universal", "worst"):
        return run_suite(args, victim)
    args.spatial, args.temporal = args.spatial or "l2", args.temporal or "l2"
    attack = attack_from_args(args)
    result = evaluate(victim, args.env, attack, episodes=args.episodes, seed=args.seed,
                      deterministic=not args.stochastic, progress=not args.no_progress,
                      agent_name=str(args.agent))
    if args.json:
        result.to_json(args.json)
    print_result(result)
    if getattr(args, "video", None):
        film_from_args(args, victim, result)
    return 0


def _check_json_path(path: str | None) -> None:
    """--json FILE: refuse a folder (or a file under a non-folder) before anything runs."""
    from pathlib import Path

    from robust_rl.errors import UserError, short

    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise UserError(f"--json {short(path)} is a folder; give a file path, e.g. {short(str(p / 'result.json'))}")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UserError(f"--json {short(path)}: {short(str(parent))} is a file, not a folder")
            break


def film_from_args(args, victim, result) -> None:
    """--video DIR: film the evaluation's worst attacked episode beside the nominal one on the same seed."""
    from robust_rl.eval.video import record_attack_video

    worst = min(result.records, key=lambda r: r["return"])
    video = record_attack_video(victim, args.env, attack_from_args(args), seed=args.seed, episode=worst["episode"],
                                out_dir=args.video, max_steps=args.video_steps, deterministic=not args.stochastic,
                                size=args.video_size, agent_name=str(args.agent))
    console().print(f"video of episode {worst['episode']} (seed {worst['seed']}, return {worst['return']:.1f} in the "
                    f"evaluation): nominal {video.nominal['return']:.1f}, attacked {video.attacked['return']:.1f} "
                    f"over {video.attacked['length']} steps, {video.wall_s['total_s']:.1f} s: "
                    + ", ".join(str(p) for p in video.paths), highlight=False, soft_wrap=True)
