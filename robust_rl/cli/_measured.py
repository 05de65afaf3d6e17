"""What ``robust-rl attack`` and ``train`` say about what they measured: the observation statistics applied (or
none), the loud warning when a model looks trained with statistics it was not given, the nominal baseline beside
an attacked run in ``--json``."""

from __future__ import annotations


def stats_line(victim) -> str:
    """Which observation statistics the evaluation applies: their file, or none."""
    path = getattr(victim, "vecnormalize_path", None)
    if getattr(victim, "normalizer", None) is not None:
        return f"observation statistics: {path if path is not None else 'given'}"
    if path is not None:
        return f"observation statistics: none ({path} does not normalise observations)"
    return "observation statistics: none"


def warn_loudly(message: str) -> None:
    """A warning that must not be missed: bold, on stderr."""
    from rich.console import Console
    from rich.text import Text

    Console(stderr=True, soft_wrap=True).print(Text.assemble(("WARNING: ", "bold red"), message), highlight=False)


def load_victim(args):
    """``load_agent`` for the CLI: ``--best``, ``--vecnormalize``, ``--exp-id``, and the normalisation warning kept
    for ``announce``. An rl-zoo logs folder in ``args.agent`` is replaced by the run folder it picked, so the
    table and ``--json`` name the experiment evaluated."""
    import warnings

    from robust_rl.agents import load_agent
    from robust_rl.agents.norm_check import NormalisationWarning
    from robust_rl.agents.zoo_logs import is_zoo_logs

    exp_id = getattr(args, "exp_id", None)
    picks_a_run = exp_id is not None or is_zoo_logs(args.agent, args.algo)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NormalisationWarning)  # printed by announce, loudly
        victim = load_agent(args.agent, args.algo, env_id=args.env, best=getattr(args, "best", False),
                            vecnormalize=getattr(args, "vecnormalize", None), exp_id=exp_id)
    if picks_a_run:
        args.agent = str(victim.path.parent)  # logs/<algo>/<env>_<N>/, the model's folder
    return victim


def announce(victim, args) -> None:
    """Before an evaluation: which observation statistics it applies, and the warning if they look missing."""
    print(stats_line(victim), flush=True)
    if getattr(victim, "stats_warning", None):
        warn_loudly(victim.stats_warning)


def remind(victim) -> None:
    """After the table: the missing-statistics warning once more, short, where the eye lands."""
    if getattr(victim, "stats_warning", None):
        warn_loudly("these returns were measured WITHOUT observation statistics, on a model that looks trained "
                    "with them (see the warning above): pass --vecnormalize FILE")


def with_nominal(data: dict, nominal, victim, per_step: dict | None = None) -> dict:
    """The ``--json`` dict with the nominal run on the same seeds: ``nominal_mean_return``, ``change`` (mean
    return − nominal), per episode ``nominal_return`` and ``change``; ``config.obs_stats`` (the file applied or
    None), ``config.env_kwargs`` and, for random/MAS, ``config.window_budget`` / ``config.horizon`` /
    ``config.step_rule``."""
    path = getattr(victim, "vecnormalize_path", None)
    data["config"]["obs_stats"] = str(path) if path is not None and victim.normalizer is not None else None
    data["config"]["env_kwargs"] = dict(getattr(victim, "env_kwargs", None) or {})
    if per_step is not None:
        data["config"].update(window_budget=per_step["B"], horizon=per_step["H"], step_rule=per_step["rule"])
    if nominal is None:
        return data
    data["nominal_mean_return"] = nominal.mean_return
    data["change"] = data["mean_return"] - nominal.mean_return
    for ep, base in zip(data["episodes"], nominal.records, strict=True):
        if ep["seed"] != base["seed"]:  # pragma: no cover - both runs draw the same seed list
            raise RuntimeError("the nominal run's seeds differ from the attacked run's")
        ep["nominal_return"] = base["return"]
        ep["change"] = ep["return"] - base["return"]
    return data


def write_json(path, data: dict) -> None:
    """Write ``data`` as JSON at ``path``, atomically (``robust_rl.io.atomic_write``)."""
    import json

    from robust_rl.io import atomic_write

    atomic_write(path, json.dumps(data, indent=1, default=float), mkdir=True)
