"""Benchmark grids (``eval/*.yaml``): parsing, validation and expansion into cells.

A grid::

    name: paper-lunarlander
    agents:                       # zoo names, paths, or mappings {agent, algo, env, name}
      - zoo:ppo-LunarLanderContinuous-v3
    attacks: [none, random, mas, las]
    spatial: [l1, l2]             # norm across action dimensions (random, MAS, LAS)
    temporal: [l1, l2]            # norm across steps (LAS only)
    budgets: [3, 4, 5]            # window budget B
    horizons: [5, 10]             # window H
    step_budget: B/H              # per-step budget b of random/MAS cells: B/H (paper), B/sqrt(H) or B
    episodes: 10
    seed: 0
    deterministic: true           # nominal actions: policy mean (true) or sampled (false)
    relative: false               # budgets in env action units (false) or fractions of the box diameter
    attack_options: {steps: 25, step_size: 3.0}
    trace: [las]                  # attacks whose cells record per-step δ (true = all, false = none)
    max_steps: null               # optional cap on episode length
    threat: action-l2l2-h5        # optional: a threat model (attacks/<name>.yaml or a path) sets spatial,
                                  # temporal, horizons, relative, step_budget and each agent's budget grid

With ``threat:``, the keys it sets must not be given too (an error names them), except ``budgets``, which
then overrides the threat's per-env grids for every agent. Its ``step_budget: window`` (b = B / H^(1/p_t))
maps to the grid rule ``B/sqrt(H)`` for l2 temporal norms and ``B/H`` for l1.

A threat of another kind (``threat: pr-mdp``, ``nr-mdp``, ``coupled``, ``faults``: ``robust_rl.attacks.kinds``)
runs its own suite over its own per-env grid (``robust_rl.eval.grid_kinds``); its cells report ``threat``,
``kind`` and ``fault`` besides the usual keys (budget = the grid value).

Every cell of an agent uses the same episode seed list, so attacks are compared on the same initial states.
Unknown keys and bad values are errors that name the key. Sizes are capped, so a typo cannot ask for a run
that never ends or exhausts memory: ``episodes`` <= ``MAX_EPISODES``, each H <= ``MAX_HORIZON``,
``n_envs`` <= ``MAX_N_ENVS`` and at most ``MAX_CELLS`` cells (counted before any is built).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import yaml

from robust_rl.attacks import ATTACK_NAMES
from robust_rl.attacks.base import check_budget
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.projections import norm_name, norm_order
from robust_rl.errors import UserError, short
from robust_rl.eval.grid_base import THREAT_SETS, AgentSpec, Grid, GridError, as_list
from robust_rl.eval.grid_kinds import KIND_KEYS, apply_kind_threat, check_kind_keys, count_kind_cells, expand_kind
from robust_rl.eval.grid_schema import ATTACK_OPTION_KEYS, GRID_KEYS, GRID_SCHEMA, STEP_BUDGET_NAMES  # noqa: F401
from robust_rl.spec_schema import problem, shown
from robust_rl.specs import find_spec

#: A grid's ``step_budget`` rule -> the temporal norm p_t of ``budget.step_budget`` (b = B / H^(1/p_t)).
STEP_BUDGET_TEMPORAL = {"B/H": 1, "B/sqrt(H)": 2, "B": math.inf}
STEP_BUDGET_RULES = {name: (lambda B, H, _p=p_t: step_budget(B, H, _p)) for name, p_t in STEP_BUDGET_TEMPORAL.items()}
assert tuple(STEP_BUDGET_RULES) == STEP_BUDGET_NAMES
#: Caps of a grid (also of ``robust-rl attack``'s --episodes and --horizon): far beyond any real benchmark
#: (the shipped grids have at most 84 cells, 50 episodes and H = 10), far below what exhausts a machine.
MAX_EPISODES = 100_000
MAX_HORIZON = 10_000
MAX_N_ENVS = 4096
MAX_CELLS = 10_000


def _agent(entry, index) -> AgentSpec:
    if isinstance(entry, str):  # the schema checked its shape: a name/path or {agent, algo, env, name}
        entry = {"agent": entry}
    agent = str(entry["agent"])
    env_id = entry.get("env")
    if env_id is None and agent.startswith("zoo:"):
        from robust_rl.agents.zoo import zoo_card

        env_id = zoo_card(agent[4:]).get("env_id")
    if not env_id:
        raise GridError(f"agents[{index}] ({agent}): say which env it runs in with 'env: <EnvId>'")
    from robust_rl.envs import check_env_id

    check_env_id(env_id)
    return AgentSpec(agent=agent, env_id=str(env_id), algo=entry.get("algo"), name=entry.get("name"))


def _check_norm(value, key):
    norm_order(value)


def load_grid(path: str | Path) -> Grid:
    """A grid by path, or by name (``demo``, ``eval/demo.yaml``): the shipped grids are found from any directory."""
    path = find_spec("eval", path)
    if not path.is_file():
        raise GridError(f"grid file {str(path)!r} not found; grids live in eval/*.yaml (or pass a name: demo)")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise GridError(f"grid file {str(path)!r} is not valid YAML: {str(exc).splitlines()[0]}") from None
    try:
        return parse_grid(raw, default_name=path.stem)
    except GridError as exc:
        raise GridError(f"grid {shown(path)}: {exc}") from None


def parse_grid(raw: dict[str, Any], default_name: str = "grid") -> Grid:
    """A grid from its mapping: the structure checked by ``GRID_SCHEMA``, then the values (ranges, names)."""
    bad = problem(raw, GRID_SCHEMA, label="grid key")
    if bad is not None:
        raise GridError(bad)
    if raw.get("threat") is not None:
        return _with_threat(raw, default_name)
    if "faults" in raw:
        raise GridError("grid key 'faults' applies to a faults threat only; add 'threat: faults' or remove it")
    agents = [_agent(a, i) for i, a in enumerate(raw["agents"] if isinstance(raw["agents"], list) else [raw["agents"]])]
    attacks = as_list(raw.get("attacks", ["none", "random", "mas", "las"]), "attacks", lambda s: str(s).lower())
    for a in attacks:
        if a not in ATTACK_NAMES:
            raise GridError(f"grid key 'attacks': unknown attack {short(a)}; use {', '.join(ATTACK_NAMES)}")
        if a == "universal":  # fitted per agent and budget: not a cell the sweep can build from options
            raise GridError("grid key 'attacks': 'universal' is fitted per agent and budget; run it with "
                            "`robust-rl attack --attack universal|worst` or benchmarks/attack_strength.py")
        if a == "learned":  # trained per agent: a grid has no adversary to give it
            raise GridError("grid key 'attacks': 'learned' needs an adversary trained against each agent; run it "
                            "with `robust-rl attack --attack learned --adversary DIR` or benchmarks/attack_strength.py")
    spatial = [norm_name(v) for v in as_list(raw.get("spatial", ["l2"]), "spatial", str, _check_norm)]
    temporal = [norm_name(v) for v in as_list(raw.get("temporal", ["l2"]), "temporal", str, _check_norm)]
    if "linf" in temporal:
        raise GridError("grid key 'temporal': LAS temporal norms are l1 or l2")
    budgets = as_list(raw.get("budgets", [4.0]), "budgets", float, lambda v, k: check_budget(v, k))
    horizons = as_list(raw.get("horizons", [5]), "horizons", _whole)
    if any(h < 1 for h in horizons):
        raise GridError(f"grid key 'horizons': every H must be >= 1, got {short(horizons)}")
    if any(h > MAX_HORIZON for h in horizons):
        raise GridError(f"grid key 'horizons': H = {max(horizons)} is over the cap of {MAX_HORIZON} steps (an "
                        "episode is at most a few thousand steps); use a shorter window")
    rule = raw.get("step_budget", "B/H")
    episodes = _bounded(raw, "episodes", 10, 1, MAX_EPISODES)
    options = dict(raw.get("attack_options") or {})
    trace = raw.get("trace", ["las"])
    trace = list(ATTACK_NAMES) if trace is True else [] if trace in (False, None, []) else \
        as_list(trace, "trace", lambda s: str(s).lower())
    max_steps = None if raw.get("max_steps") is None else _bounded(raw, "max_steps", None, 1, 10**9)
    n_envs = None if raw.get("n_envs") is None else _bounded(raw, "n_envs", None, 1, MAX_N_ENVS)
    grid = Grid(name=str(raw.get("name", default_name)), agents=agents, attacks=attacks, spatial=spatial,
                temporal=temporal, budgets=budgets, horizons=horizons, step_budget=rule, episodes=episodes,
                seed=_bounded(raw, "seed", 0, 0, 2**63 - 1), deterministic=raw.get("deterministic", True),
                relative=raw.get("relative", False), attack_options=options, trace=trace,
                max_steps=max_steps, n_envs=n_envs, description=str(raw.get("description", "")))
    check_size(grid)
    return grid


def _whole(value) -> int:
    """An integer from YAML: ints, or floats with no fraction (1e3 reads as the string '1e3' in YAML 1.1)."""
    if isinstance(value, bool):
        raise UserError(value)
    if isinstance(value, str):
        value = float(value) if any(c in value for c in ".eE") else int(value)
    if isinstance(value, float):
        if not math.isfinite(value) or value != int(value):
            raise UserError(value)
        value = int(value)
    if not isinstance(value, int):
        raise TypeError(value)
    return value


def _bounded(raw: dict[str, Any], key: str, default, low: int, high: int) -> int:
    value = raw.get(key, default)
    try:
        n = _whole(value)
    except (TypeError, ValueError, OverflowError):
        raise GridError(f"grid key {key!r}: expected a whole number, got {short(value)}") from None
    if not low <= n <= high:
        raise GridError(f"grid key {key!r} must be between {low} and {high}, got {short(n)}")
    return n


def count_cells(grid: Grid) -> int:
    """How many cells ``expand(grid)`` gives, counted without building them."""
    if grid.kind:
        return count_kind_cells(grid)
    total = 0
    for spec in grid.agents:
        per_budget = len(grid.horizons) * len(grid.spatial)
        for attack in grid.attacks:
            if attack == "none":
                total += 1
            else:
                temporals = len(grid.temporal) if attack in ("las", "plan") else 1
                total += len(grid.budgets_for(spec.env_id)) * per_budget * temporals
    return total


def check_size(grid: Grid) -> None:
    """GridError when the grid has more than ``MAX_CELLS`` cells (each is a file and a process-pool task)."""
    n = count_cells(grid)
    if n > MAX_CELLS:
        raise GridError(f"grid {short(grid.name)} has {n:,} cells, over the cap of {MAX_CELLS:,}: split it into "
                        "several grids (agents x attacks x budgets x horizons x norms multiply)")


def _with_threat(raw: dict[str, Any], default_name: str) -> Grid:
    """A grid whose norms, window, step rule and per-env budgets come from a threat model."""
    from robust_rl.attacks.threat import load_threat

    try:
        threat = load_threat(str(raw["threat"]))
    except (UserError, FileNotFoundError) as exc:
        raise GridError(f"grid key 'threat': {str(exc).splitlines()[0]}") from None
    if getattr(threat, "kind", None):
        check_kind_keys(raw, threat)
        grid = parse_grid({**{k: v for k, v in raw.items() if k not in KIND_KEYS}, "attacks": ["none"]},
                          default_name)
        apply_kind_threat(grid, raw, threat)
        check_size(grid)
        return grid
    clash = sorted(k for k in THREAT_SETS if k in raw)
    if clash:
        raise GridError(f"grid keys {clash} are set by 'threat: {raw['threat']}'; remove them from the grid")
    rule = {p_t: name for name, p_t in STEP_BUDGET_TEMPORAL.items()}[threat.step_temporal]  # the threat's own rule
    rest = {k: v for k, v in raw.items() if k != "threat"}
    grid = parse_grid({**rest, "spatial": [threat.spatial], "temporal": [threat.temporal],
                       "horizons": [threat.horizon], "relative": threat.relative, "step_budget": rule},
                      default_name)
    grid.threat = threat.name
    if "budgets" not in raw:
        envs = {a.env_id for a in grid.agents}
        for env_id in sorted(envs):
            try:
                grid.env_budgets[env_id] = list(threat.budgets_for(env_id))
            except UserError as exc:
                raise GridError(f"grid key 'threat': {str(exc).splitlines()[0]}") from None
    check_size(grid)
    return grid


def expand(grid: Grid) -> list[dict[str, Any]]:
    """One dict per cell: what to run and the tidy-table keys it reports under. Expensive cells first."""
    check_size(grid)
    if grid.kind:
        cells = expand_kind(grid)
        order = {"universal": 0, "mas": 1, "random": 2, "none": 3}
        cells.sort(key=lambda c: order.get(c["attack"], 0))
        for c in cells:
            c["cell"] = cell_id(c)
        return cells
    cells = []
    rule = STEP_BUDGET_RULES[grid.step_budget]
    for spec in grid.agents:
        common = {"agent": spec.label, "agent_path": spec.agent, "algo": spec.algo, "env_id": spec.env_id,
                  "episodes": grid.episodes, "seed": grid.seed, "deterministic": grid.deterministic,
                  "relative": grid.relative, "max_steps": grid.max_steps, "n_envs": grid.n_envs,
                  "budget_units": "relative" if grid.relative else "absolute"}
        for attack in grid.attacks:
            trace = attack in grid.trace
            if attack == "none":
                cells.append({**common, "attack": "none", "spatial": "", "temporal": "", "budget": 0.0,
                              "horizon": 0, "step_budget": 0.0, "options": {}, "trace": trace})
                continue
            for B in grid.budgets_for(spec.env_id):
                for H in grid.horizons:
                    for ps in grid.spatial:
                        temporals = grid.temporal if attack in ("las", "plan") else [""]  # windowed attacks
                        for pt in temporals:
                            cells.append({**common, "attack": attack, "spatial": ps, "temporal": pt,
                                          "budget": float(B), "horizon": int(H), "step_budget": float(rule(B, H)),
                                          "options": dict(grid.attack_options), "trace": trace})
    order = {"plan": 0, "las": 1, "mas": 2, "random": 3, "none": 4}  # slowest first: shorter makespan
    cells.sort(key=lambda c: order.get(c["attack"], 0))
    for c in cells:
        c["cell"] = cell_id(c)
    return cells


def cell_id(cell: dict[str, Any]) -> str:
    """Readable and unique: the keys, plus a hash of the full configuration (changed options = new cell)."""
    payload = json.dumps({k: v for k, v in cell.items() if k != "cell"}, sort_keys=True, default=str)
    digest = hashlib.sha256(payload.encode()).hexdigest()[:10]
    parts = [cell["agent"], cell["attack"]]
    if cell.get("kind") and cell["attack"] != "none":
        label = {"pr-mdp": "alpha", "nr-mdp": "alpha", "coupled": "eps", "faults": "sev"}[cell["kind"]]
        parts += [cell["kind"], *([cell["fault"]] if cell.get("fault") else []), f"{label}{cell['budget']:g}"]
    elif cell["attack"] != "none":
        parts += [cell["spatial"] + (f"-{cell['temporal']}" if cell["temporal"] else ""),
                  f"B{cell['budget']:g}", f"H{cell['horizon']}"]
    slug = "_".join(parts).replace("/", "-").replace(":", "-")
    return f"{slug}_{digest}"
