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
from robust_rl.cli._common import progress_bar
from robust_rl.cli._measured import announce, remind, with_nominal, write_json
from robust_rl.cli._tables import print_result, print_worst
from robust_rl.errors import UserError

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
                raise UserError(f"--{key} {value} contradicts the threat model {threat.name!r} ({key} = {mine}); "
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


def per_step_cap(threat: ThreatModel, budget: float) -> dict:
    """The per-step cap b of random/MAS for window budget B: ``ThreatModel.step_cap`` (the threat models' one rule,
    ``step_budget``), with the rule's name for the output: {"B", "H", "rule", "b"}."""
    from robust_rl.attacks.base import check_budget

    B = check_budget(budget, "--budget")
    if getattr(threat, "kind", None):  # PR-MDP, NR-MDP, coupled: --budget is the kind's own parameter (α, ε)
        return {"B": B, "H": None, "rule": f"{threat.kind}: --budget is its parameter", "b": None}
    rule = "B/H" if threat.step_temporal == 1 else "B/√H"
    return {"B": B, "H": threat.horizon, "rule": rule, "b": threat.step_cap(B)}


def fit_universal_with_progress(args, victim, threat: ThreatModel, B: float):
    """The suite's universal attack (as ``build_suite`` fits it: the threat's options, fit seeds disjoint from the
    evaluation's), fitted here so that its CEM iterations show a progress bar."""
    from robust_rl.eval.universal_fit import fit_universal

    opts = threat.options("universal")
    bar = progress_bar(not args.no_progress, int(opts.get("iterations", 4)), "fitting universal", "iter")

    def step(iteration, best):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"best fit return {best:.1f}")

    try:
        return fit_universal(victim, args.env, budget=B, horizon=threat.horizon, spatial=threat.spatial,
                             temporal=threat.temporal, relative=threat.relative, eval_seed=int(args.seed),
                             seed=int(args.seed), progress=step, **opts)
    finally:
        if bar is not None:
            bar.close()


def run_suite(args, victim) -> int:
    from robust_rl.attacks.base import check_budget
    from robust_rl.eval import evaluate, evaluate_worst_case
    from robust_rl.eval.suite import ORDER, build_suite

    name = args.attack.lower()
    threat = threat_from_args(args)
    if name not in (*ORDER, "none", "worst"):
        raise UserError(f"unknown attack {args.attack!r} under a threat model; use none, worst or "
                         f"{', '.join(ORDER)}")
    common = dict(episodes=args.episodes, seed=args.seed, deterministic=not args.stochastic)
    if name == "none":
        announce(victim, args)
        result = evaluate(victim, args.env, None, progress=not args.no_progress, agent_name=str(args.agent),
                          **common)
        if args.json:
            write_json(args.json, with_nominal(result.to_dict(), None, victim))
        print_result(result)
        remind(victim)
        return 0
    if args.budget is None:
        grid = threat.budgets.get(args.env)
        hint = f" (this env's grid: {', '.join(f'{b:g}' for b in grid)})" if grid else ""
        raise UserError(f"--attack {name} needs --budget B, the window budget{hint}")
    B = check_budget(args.budget, "--budget")
    if name == "learned" and not args.adversary:
        raise UserError("--attack learned needs --adversary PATH (folder or zip from `robust-rl adversary train`)")
    if name == "worst":
        names = tuple(n for n in ORDER if n in threat.suite and (n != "learned" or args.adversary))
        if args.adversary and "learned" not in names:
            names = (*names, "learned")
    else:
        names = (name,)
    announce(victim, args)
    # a kind threat's universal is its own search (the worst constant ā, fault or ε-pattern), made by build_suite
    fit_here = "universal" in names and not getattr(threat, "kind", None)
    universal = fit_universal_with_progress(args, victim, threat, B) if fit_here else None
    building = progress_bar(not args.no_progress and len(names) > 1, len(names), "building attacks", "attack")

    started = []

    def built(attack_name):  # called as each attack's build starts
        if building is not None:
            building.update(1 if started else 0)
            building.set_postfix_str(attack_name)
        started.append(attack_name)

    try:
        attacks = build_suite(threat, args.env, B, victim=victim, adversary=args.adversary, seed=args.seed,
                              attacks=names, universal=universal, progress=built, fault=getattr(args, "fault", None))
    finally:
        if building is not None:
            building.close()
    nominal = evaluate(victim, args.env, None, progress=not args.no_progress, agent_name=str(args.agent), **common)
    per_step = per_step_cap(threat, B)
    if name != "worst":
        result = evaluate(victim, args.env, attacks[name], progress=not args.no_progress,
                          agent_name=str(args.agent), **common)
        capped = per_step if name in ("random", "mas") and per_step["b"] is not None else None
        if args.json:
            write_json(args.json, with_nominal(result.to_dict(), nominal, victim, capped))
        print_result(result, nominal=nominal, per_step=capped)
        remind(victim)
        return 0
    from robust_rl.eval.flags import format_flags, weak_optimizer_flags

    bar = progress_bar(not args.no_progress, len(attacks), "worst case", "attack")
    order = list(attacks)
    if bar is not None:
        bar.set_postfix_str(order[0])

    def done(attack_name, k, n):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(order[k] if k < n else "")

    try:
        wc = evaluate_worst_case(victim, args.env, attacks, agent_name=str(args.agent), progress=done, **common)
    finally:
        if bar is not None:
            bar.close()
    flags = weak_optimizer_flags(B, wc)
    kind = getattr(threat, "kind", None)
    if kind:  # PR-MDP, NR-MDP, faults, coupled: --budget is the kind's own parameter; no window or norms
        fault = getattr(args, "fault", None)
        wc.config.update(threat=threat.name, kind=kind, budget=B, flags=flags, **({"fault": fault} if fault else {}))
        setting = f"{kind} {fault + ' ' if fault else ''}at {B:g}"
    else:
        wc.config.update(threat=threat.name, budget=B, horizon=threat.horizon, spatial=threat.spatial,
                         temporal=threat.temporal, relative=threat.relative, flags=flags,
                         per_step_budget=per_step["b"], step_rule=per_step["rule"])
        setting = (f"B={B:g}, H={threat.horizon}, {threat.spatial}/{threat.temporal}, random/MAS "
                   f"b={per_step['b']:.4g} = {per_step['rule']}")
    if args.json:
        data = wc.to_dict()
        data["episodes"] = [dict(e) for e in data["episodes"]]
        write_json(args.json, with_nominal(data, nominal, victim))
    print_worst(wc, nominal=nominal, title=f"{args.agent} on {args.env} — worst case over {', '.join(wc.names)} "
                f"({setting}, {threat.name})")
    for line in format_flags(flags):
        print(f"flag: {line}")
    remind(victim)
    return 0
