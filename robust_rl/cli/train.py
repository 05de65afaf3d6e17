"""``robust-rl train``: train an agent from a recipe (resumable), optionally with an in-loop adversary."""

from __future__ import annotations

from robust_rl.cli._common import number, positive_int
from robust_rl.errors import UserError


def add_parser(sub) -> None:
    t = sub.add_parser("train", help="train an agent from a recipe (resumable)")
    t.add_argument("recipe", help="train/<algo>.yaml")
    t.add_argument("--env", required=True, help="gymnasium env id (a key of the recipe, or its default:)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--timesteps", type=positive_int, default=None, help="override the recipe's n_timesteps")
    t.add_argument("--out", default="runs", help="parent folder of the run folder")
    t.add_argument("--name", default=None, help="run folder name (default <algo>-<env>-s<seed>)")
    t.add_argument("--tensorboard", default=None, metavar="DIR", help="TensorBoard log folder")
    t.add_argument("--init-from", default=None, metavar="ZIP", help="start from this model (fine-tuning)")
    t.add_argument("--adversary", default=None, help="in-loop attack: random | mas | las | learned (ATLA)")
    t.add_argument("--threat", default=None, metavar="THREAT",
                   help="threat model (attacks/<name>.yaml) of the in-loop attack: its horizon, norms and "
                        "per-step rule; --adv-budget is then its window budget B")
    t.add_argument("--adv-budget", type=number, default=None)
    t.add_argument("--adv-horizon", type=positive_int, default=None)
    t.add_argument("--adv-prob", type=number, default=None, help="fraction of episodes attacked")
    t.add_argument("--cpu-budget", type=number, default=None, metavar="SECONDS",
                   help="stop after this many CPU seconds of the training process (saved as the final model)")
    t.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    t.add_argument("--eval-episodes", type=int, default=5, metavar="N",
                   help="episodes of the closing evaluation of the final model, unattacked, seed 0 (0: none; "
                   "default 5)")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=run)


def run(args) -> int:
    from robust_rl.train.runner import train

    adversary = None
    if args.adversary or args.threat:
        adversary = {"attack": args.adversary} if args.adversary else {}
        for key, value in (("budget", args.adv_budget), ("horizon", args.adv_horizon), ("prob", args.adv_prob),
                           ("threat", args.threat)):
            if value is not None:
                adversary[key] = value
    run_dir = train(args.recipe, args.env, seed=args.seed, timesteps=args.timesteps, out=args.out, name=args.name,
                    tensorboard=args.tensorboard, adversary=adversary, init_from=args.init_from,
                    cpu_budget=args.cpu_budget, progress=not args.no_progress, threads=args.threads)
    if args.eval_episodes > 0:
        try:
            summarise(run_dir, args.env, episodes=args.eval_episodes, progress=not args.no_progress)
        except UserError as exc:  # the run is saved either way; say why there is no summary, in one line
            print(f"evaluation: skipped ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})")
    print(run_dir)
    return 0


def summarise(run_dir, env_id: str, *, episodes: int, progress: bool) -> None:
    """The closing evaluation of a finished run: its final model (and statistics), unattacked, on the seeds
    ``robust-rl attack --agent RUN --attack none --episodes N`` uses, printed in two lines."""
    import warnings
    from pathlib import Path

    import yaml

    from robust_rl.agents import load_agent
    from robust_rl.agents.norm_check import NormalisationWarning
    from robust_rl.cli._measured import stats_line
    from robust_rl.eval import evaluate

    config = yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NormalisationWarning)  # the run's own statistics lie beside it
        victim = load_agent(Path(run_dir) / "model.zip", config.get("algo"), env_id=env_id)
    victim.env_kwargs = dict((config.get("hyperparameters") or {}).get("env_kwargs") or {})
    res = evaluate(victim, env_id, None, episodes=episodes, seed=0, progress=progress, agent_name=str(run_dir))
    s = res.summary()
    print(f"evaluation: {episodes} episodes of the final model on {env_id} (unattacked, deterministic, seed 0): "
          f"return {s['mean']:.1f} ± {s['std']:.1f} (min {s['min']:.1f}, max {s['max']:.1f}), mean length "
          f"{s['mean_length']:.0f}; {stats_line(victim)}")
