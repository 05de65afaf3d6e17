"""``robust-rl attack``: evaluate one agent under one attack."""

from __future__ import annotations

import math

from robust_rl.attacks.projections import norm_order
from robust_rl.attacks.registry import is_windowed
from robust_rl.cli._common import console, env_kwargs_arg, episodes_int, horizon_int, number, positive_int
from robust_rl.cli._measured import announce, load_victim, remind, with_nominal, write_json
from robust_rl.cli._suite import per_step_cap, run_suite, threat_from_args
from robust_rl.cli._tables import print_result
from robust_rl.errors import UserError


def add_parser(sub) -> None:
    a = sub.add_parser("attack", help="evaluate one agent under one attack")
    a.add_argument("--agent", required=True, help="an SB3 .zip, an rl-zoo run folder (logs/ALGO/ENV_N/), a Hub "
                   "folder (ALGO-ENV.zip with config.yml, vec_normalize.pkl), or zoo:NAME (see `robust-rl zoo list`)")
    a.add_argument("--algo", default=None, help="algorithm of the .zip (ppo, a2c, sac, td3, ddpg, ddqn; sb3-contrib's "
                   "tqc, trpo, crossq); read from the agent's folder or guessed from the file when omitted")
    a.add_argument("--vecnormalize", default=None, metavar="FILE",
                   help="VecNormalize statistics saved with the model (default: the agent folder's, or "
                   "vecnormalize.pkl / vec_normalize.pkl beside the .zip); the output names the file applied")
    a.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY=VALUE",
                   help="keyword arguments of the env (gymnasium.make), values as Python literals, e.g. "
                   "--env-kwargs continuous=True gravity=-9.8; they win over the agent folder's env_kwargs")
    a.add_argument("--gym-packages", nargs="+", default=None, metavar="MODULE",
                   help="modules to import before the env is made, so that the custom envs they register exist")
    a.add_argument("--env", default=None, help="gymnasium env id, e.g. LunarLanderContinuous-v3 (required unless "
                   "the agent's folder names it)")
    a.add_argument("--best", action="store_true", help="rl-zoo run folder: attack best_model.zip instead of ENV.zip")
    a.add_argument("--exp-id", type=int, default=None, metavar="N",
                   help="--agent an rl-zoo logs folder (rl_zoo3's -f, with --algo and --env): attack the run "
                   "logs/ALGO/ENV_N/ (0 or omitted: the latest experiment, as rl_zoo3.enjoy --exp-id)")
    a.add_argument("--attack", default="las", help="none | random | mas | las | universal | plan | learned | worst "
                   "(worst: every attack of the threat's suite on the same seeds, the per-seed minimum)")
    a.add_argument("--threat", default=None, metavar="FILE",
                   help="threat model (attacks/<name>.yaml or a path): its norms, H, per-step rule and suite options")
    a.add_argument("--fault", default=None, metavar="NAME",
                   help="with --threat faults: which fault (stuck, drop, delay, gain); --budget is then its severity "
                   "(faulty actuators, delay k or lost gain, as the file's grid for the env lists)")
    a.add_argument("--budget", type=number, default=None, metavar="B",
                   help="the window budget B, whatever the attack and flags: per window of H steps (--horizon, or "
                   "the threat's) the temporal norm of the per-step norms of δ is at most B. Random and MAS, which "
                   "cap each step, get b = B / H^(1/p_t): B/√H for the l2 temporal norm (B/√5 by default), B/H for "
                   "l1 (or the threat file's step_budget rule); the derived b is printed")
    a.add_argument("--horizon", type=horizon_int, default=None,
                   help="window H of --budget, and LAS's look-ahead (default 5)")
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
        raise UserError(f"unknown attack {args.attack!r}; use one of {', '.join(ATTACK_NAMES)}")
    for flag, value in (("--spatial", args.spatial), ("--temporal", args.temporal)):
        try:
            norm_order(value)
        except UserError:
            raise UserError(f"{flag}: unsupported norm {value!r}; use l1, l2 (or linf for --spatial)") from None
    if norm_order(args.temporal) == math.inf:
        raise UserError(f"--temporal: unsupported norm {args.temporal!r}; use l1 or l2")
    if name == "none":
        return None
    if args.budget is None:
        raise UserError(f"--attack {name} needs --budget (e.g. --budget 4)")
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
            raise UserError("--attack learned needs --adversary PATH (folder or zip from `robust-rl adversary train`)")
        kwargs = {"seed": args.seed, "relative": args.relative, "adversary": args.adversary, "env_id": args.env}
    horizon, step_temporal = args.horizon, 1
    if not is_windowed(name):  # random, MAS: a per-step cap b from B by the threat models' rule (ThreatModel.step_cap)
        threat = threat_from_args(args)
        horizon, step_temporal = threat.horizon, threat.step_temporal
    return make_attack(name, budget=args.budget, horizon=horizon, spatial=args.spatial, temporal=args.temporal,
                       step_temporal=step_temporal, **kwargs)


def run(args) -> int:
    from robust_rl.envs import check_env_id
    from robust_rl.envs.registry import import_gym_packages
    from robust_rl.eval import evaluate

    if getattr(args, "video", None) and (getattr(args, "threat", None) or args.attack.lower() in (
            "none", "worst", "universal")):
        raise UserError(f"--video films one attack beside the nominal run: use --attack random, mas, las, plan or "
                         f"learned without --threat (got --attack {args.attack})")
    if getattr(args, "fault", None) and not getattr(args, "threat", None):
        raise UserError(f"--fault {args.fault} needs the faults threat: add --threat faults")
    _check_json_path(getattr(args, "json", None))
    import_gym_packages(getattr(args, "gym_packages", None))  # before any env id is looked up
    env_kwargs = env_kwargs_arg(getattr(args, "env_kwargs", None))
    victim = load_victim(args)
    args.env = args.env or victim.env_id
    if args.env is None:
        raise UserError(f"--env is required: {args.agent!r} does not name its env (e.g. --env Hopper-v5)")
    check_env_id(args.env)
    if env_kwargs:
        from robust_rl.agents.folders import check_env_kwargs

        victim.env_kwargs = {**victim.env_kwargs, **check_env_kwargs(args.env, env_kwargs, "--env-kwargs")}
    if getattr(args, "threat", None) or args.attack.lower() in ("universal", "worst"):
        return run_suite(args, victim)
    args.spatial, args.temporal = args.spatial or "l2", args.temporal or "l2"
    attack = attack_from_args(args)
    per_step = None if attack is None or is_windowed(args.attack) else per_step_cap(threat_from_args(args), args.budget)
    announce(victim, args)
    common = dict(episodes=args.episodes, seed=args.seed, deterministic=not args.stochastic,
                  progress=not args.no_progress, agent_name=str(args.agent))
    nominal = None if attack is None else evaluate(victim, args.env, None, **common)
    result = evaluate(victim, args.env, attack, **common)
    if args.json:
        write_json(args.json, with_nominal(result.to_dict(), nominal, victim, per_step))
    print_result(result, nominal=nominal, per_step=per_step)
    remind(victim)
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
    from robust_rl.report.video import record_attack_video

    worst = min(result.records, key=lambda r: r["return"])
    video = record_attack_video(victim, args.env, attack_from_args(args), seed=args.seed, episode=worst["episode"],
                                out_dir=args.video, max_steps=args.video_steps, deterministic=not args.stochastic,
                                size=args.video_size, agent_name=str(args.agent))
    console().print(f"video of episode {worst['episode']} (seed {worst['seed']}, return {worst['return']:.1f} in the "
                    f"evaluation): nominal {video.nominal['return']:.1f}, attacked {video.attacked['return']:.1f} "
                    f"over {video.attacked['length']} steps, {video.wall_s['total_s']:.1f} s: "
                    + ", ".join(str(p) for p in video.paths), highlight=False, soft_wrap=True)
