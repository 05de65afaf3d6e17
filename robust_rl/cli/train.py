"""``robust-rl train``: train an agent from a recipe (resumable), optionally with an in-loop adversary."""

from __future__ import annotations

from robust_rl.cli._common import number, positive_int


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
    print(run_dir)
    return 0
