"""Grids over a threat of another kind (``pr-mdp``, ``nr-mdp``, ``coupled``, ``faults``): their keys and cells.

Such a grid runs the threat's own suite over its own per-env grid: α for the takeover kinds, ε for coupled,
each fault's severity for faults. ``attacks`` lists ``none`` and attacks of that kind's suite (default:
``none`` and the file's suite but ``learned``), ``budgets`` overrides the grid (checked against the kind's
range: α in [0, 1]), and ``spatial``, ``temporal``, ``horizons``, ``relative``, ``step_budget`` and
``attack_options`` are errors (the threat file's suite holds the options). A faults threat also takes
``faults: [drop, delay]``, which faults to sweep (default: every fault the file grids for the agent's env). Each
cell carries the threat, cut down to its env (``KindThreat.env_spec``), in ``threat_spec``.
"""

from __future__ import annotations

from typing import Any

from robust_rl.errors import UserError, short
from robust_rl.eval.grid_base import THREAT_SETS, GridError, as_list

__all__ = ["KIND_KEYS", "apply_kind_threat", "check_kind_keys", "count_kind_cells", "expand_kind"]

#: Keys of a kind grid that ``apply_kind_threat`` reads (the rest parse as in any grid).
KIND_KEYS = ("threat", "attacks", "budgets", "faults")


def check_kind_keys(raw: dict[str, Any], threat) -> None:
    """GridError when ``raw`` gives a key that the kind threat sets itself (its grid, its suite's options)."""
    clash = sorted(k for k in (*THREAT_SETS, "attack_options") if k in raw)
    if clash:
        raise GridError(f"grid keys {clash} do not apply to 'threat: {raw['threat']}' (a {threat.kind} threat: its "
                        "per-env grid and its suite's options set them); remove them")


def apply_kind_threat(grid, raw: dict[str, Any], threat) -> None:
    """Fill ``grid`` (parsed from ``raw`` without ``KIND_KEYS``) with the kind threat's attacks, its per-env
    (per-fault) grids and each env's threat spec."""
    from robust_rl.attacks.faults import FAULTS
    from robust_rl.attacks.kinds import PARAMETER, SUITES, WHY_NOT, check_grid

    kind, name = threat.kind, raw["threat"]
    default = ["none", *(a for a in threat.suite if a != "learned")]
    attacks = as_list(raw.get("attacks", default), "attacks", lambda v: str(v).lower())
    for a in attacks:
        if a == "learned":
            raise GridError(f"grid key 'attacks': 'learned' needs an adversary trained against each agent, which a "
                            f"grid cannot give; run it with `robust-rl attack --threat {name} --attack learned` or "
                            "remove it")
        if a != "none" and a not in SUITES[kind]:
            raise GridError(f"grid key 'attacks': {a!r} does not apply to {kind} ({WHY_NOT[kind]}); use none, "
                            f"{', '.join(x for x in SUITES[kind] if x != 'learned')}")
    if len(set(attacks)) != len(attacks):
        raise GridError(f"grid key 'attacks' lists an attack twice: {short(attacks)}")
    if "faults" in raw and kind != "faults":
        raise GridError(f"grid key 'faults' applies to a faults threat only, not 'threat: {name}' ({kind}); remove it")
    given = None if raw.get("faults") is None else as_list(raw["faults"], "faults", str)
    for f in given or ():
        if f not in FAULTS:
            raise GridError(f"grid key 'faults': unknown fault {short(f)}; use {', '.join(FAULTS)}")
    override = raw.get("budgets")
    for env_id in sorted({a.env_id for a in grid.agents}):
        if env_id not in threat.budgets and (override is None or kind not in ("pr-mdp", "nr-mdp")):
            try:  # (an α grid needs nothing else per env: with 'budgets' the takeover kinds serve any env)
                threat.budgets_for(env_id)
            except UserError as exc:
                raise GridError(f"grid key 'threat': {str(exc).splitlines()[0]} (or give 'budgets:' for a "
                                "pr-mdp / nr-mdp threat)" if kind in ("pr-mdp", "nr-mdp")
                                else f"grid key 'threat': {str(exc).splitlines()[0]}") from None
        own = threat.budgets.get(env_id, ())
        if kind == "faults":
            faults = list(given) if given is not None else list(own)
            missing = [f for f in faults if f not in own]
            if missing:
                raise GridError(f"grid key 'faults': threat {threat.name!r} has no {missing[0]!r} grid for {env_id} "
                                f"(it has {', '.join(own)}); list only those, or add the grid to the threat file")
        else:
            faults = [""]
        grids = {}
        for f in faults:
            if override is None:
                grids[f] = list(own[f] if f else own)
                continue
            what = f"{kind} {PARAMETER[kind]}" + (f" of {f}" if f else "")
            try:
                grids[f] = list(check_grid(kind, override, f"grid key 'budgets' ({what}, {env_id})", f or None))
            except UserError as exc:
                raise GridError(str(exc).splitlines()[0]) from None
        grid.kind_grids[env_id] = grids
        spec_grid = None if override is None else dict(grids) if kind == "faults" else grids[""]
        grid.threat_specs[env_id] = threat.env_spec(env_id, spec_grid)
    grid.attacks, grid.threat, grid.kind = attacks, threat.name, kind
    grid.budgets = [] if override is None else [float(x) for x in (override if isinstance(override, list)
                                                                   else [override])]


def expand_kind(grid) -> list[dict[str, Any]]:
    """The cells of a kind grid: per agent, ``none`` once and each attack at each (fault,) grid value."""
    cells = []
    for spec in grid.agents:
        common = {"agent": spec.label, "agent_path": spec.agent, "algo": spec.algo, "env_id": spec.env_id,
                  "episodes": grid.episodes, "seed": grid.seed, "deterministic": grid.deterministic,
                  "relative": False, "max_steps": grid.max_steps, "n_envs": grid.n_envs,
                  "budget_units": "absolute", "threat": grid.threat, "kind": grid.kind}
        tspec = grid.threat_specs[spec.env_id]
        for attack in grid.attacks:
            trace = attack in grid.trace
            if attack == "none":
                cells.append({**common, "attack": "none", "spatial": "", "temporal": "", "budget": 0.0,
                              "horizon": 0, "step_budget": 0.0, "options": {}, "trace": trace, "fault": ""})
                continue
            for fault, values in grid.kind_grids[spec.env_id].items():
                for value in values:
                    cells.append({**common, "attack": attack, "spatial": "", "temporal": "", "budget": float(value),
                                  "horizon": 0, "step_budget": 0.0, "options": dict(tspec["suite"].get(attack, {})),
                                  "trace": trace, "fault": fault, "threat_spec": tspec})
    return cells


def count_kind_cells(grid) -> int:
    """How many cells ``expand_kind(grid)`` gives, counted without building them."""
    total = 0
    for spec in grid.agents:
        per_attack = sum(len(v) for v in grid.kind_grids[spec.env_id].values())
        total += sum(1 if a == "none" else per_attack for a in grid.attacks)
    return total
