"""``robust-rl attack`` under a threat model: ``--threat FILE``, ``--attack universal`` and ``--attack worst``.

With ``--threat`` (attacks/<name>.yaml or a path) the threat model sets the norms, H and units, ``--budget``
is the window budget B for every attack (random/MAS get the threat's per-step cap), and each attack is
built as in the threat's suite (``robust_rl.eval.suite.build_suite``) with its options; ``--steps``,
``--step-size`` (MAS/LAS) and ``--candidates``/``--iterations``/``--tail`` (plan) override them. Without
``--threat``, ``universal`` and ``worst`` use the main track's suite options (attacks/action-l2l2-h5.yaml) with
the norms and H of ``--spatial``/``--temporal``/``--horizon``.

``--attack worst`` runs every attack of the suite (``learned`` too when ``--adversary`` is given) on the same
seeds, prints the per-seed table with each seed's winner and writes ``--json`` with ``evaluate``'s
``mean_return``/``episodes`` schema plus the per-attack results and the sanity flags of that budget.
"""

from __future__ import annotations

import dataclasses

from robust_rl.attacks.threat import ThreatModel, load_threat
from robust_rl.cli._tables import print_result, print_worst

MAIN_TRACK = "action-l2l2-h5"


def threat_from_args(args) -> ThreatModel:
    from robust_rl.attacks.projections import norm_name

    given = {"spatial": args.spatial, "temporal": args.temporal, "horizon": args.horizon,
             "relative": args.relative or None}
    if getattr(args, "threat", None):
        threat = load_threat(args.threat)
        for key, value in given.items():
            if value is None:
                continue
            mine = getattr(threat, key)
            same = norm_name(value) == mine if key in ("spatial", "temporal") else value == mine
            if not same:
                raise ValueError(f"--{key} {value} contradicts the threat model {threat.name!r} ({key} = {mine}); "
                                 f"drop --{key} or use another --threat")
    else:
        base = load_threat(MAIN_TRACK)
        threat = dataclasses.replace(
            base, name=f"{MAIN_TRACK} (norms from the command line)",
            spatial=norm_name(args.spatial or base.spatial), temporal=norm_name(args.temporal or base.temporal),
            horizon=args.horizon or base.horizon, relative=bool(args.relative))
    suite = {k: dict(v) for k, v in threat.suite.items()}
    for name in ("mas", "las"):
        if args.steps is not None:
            suite.setdefault(name, {})["steps"] = args.steps
        if args.step_size is not None:
            suite.setdefault(name, {})["step_size"] = args.step_size
    for opt in ("candidates", "iterations", "tail"):
        if getattr(args, opt, None) is not None:
            suite.setdefault("plan", {})[opt] = getattr(args, opt)
    return dataclasses.replace(threat, suite=suite)


def run_suite(args, victim) -> int:
    from robust_rl.attacks.base import check_budget
    from robust_rl.eval import evaluate, evaluate_worst_case
    from robust_rl.eval.suite import ORDER, build_suite

    name = args.attack.lower()
    threat = threat_from_args(args)
    if name not in (*ORDER, "none", "worst"):
        raise ValueError(f"unknown attack {args.attack!r} under a threat model; use none, worst or "
                         f"{', '.join(ORDER)}")
    common = dict(episodes=args.episodes, seed=args.seed, deterministic=not args.stochastic)
    if name == "none":
        result = evaluate(victim, args.env, None, progress=not args.no_progress, agent_name=str(args.agent),
                          **common)
        if args.json:
            result.to_json(args.json)
        print_result(result)
        return 0
    if args.budget is None:
        grid = threat.budgets.get(args.env)
        hint = f" (this env's grid: {', '.join(f'{b:g}' for b in grid)})" if grid else ""
        raise ValueError(f"--attack {name} needs --budget B, the window budget{hint}")
    B = check_budget(args.budget, "--budget")
    if name == "learned" and not args.adversary:
        raise ValueError("--attack learned needs --adversary PATH (folder or zip from `robust-rl adversary train`)")
    if name == "worst":
        names = tuple(n for n in ORDER if n in threat.suite and (n != "learned" or args.adversary))
        if args.adversary and "learned" not in names:
            names = (*names, "learned")
    else:
        names = (name,)
    attacks = build_suite(threat, args.env, B, victim=victim, adversary=args.adversary, seed=args.seed,
                          attacks=names)
    if name != "worst":
        result = evaluate(victim, args.env, attacks[name], progress=not args.no_progress,
                          agent_name=str(args.agent), **common)
        if args.json:
            result.to_json(args.json)
        print_result(result)
        return 0
    from robust_rl.eval.flags import format_flags, weak_optimizer_flags

    wc = evaluate_worst_case(victim, args.env, attacks, agent_name=str(args.agent), **common)
    flags = weak_optimizer_flags(B, wc)
    wc.config.update(threat=threat.name, budget=B, horizon=threat.horizon, spatial=threat.spatial,
                     temporal=threat.temporal, relative=threat.relative, flags=flags)
    if args.json:
        wc.to_json(args.json)
    print_worst(wc, title=f"{args.agent} on {args.env} — worst case over {', '.join(wc.names)} "
                f"(B={B:g}, H={threat.horizon}, {threat.spatial}/{threat.temporal}, {threat.name})")
    for line in format_flags(flags):
        print(f"flag: {line}")
    return 0
