"""Kind tracks: leaderboard tracks whose threat file has a ``kind:`` (PR-MDP, NR-MDP), beside the windowed δ tracks.

A kind track (``<env>__<threat name>``, e.g. ``Hopper-v5__pr-mdp``) runs the protocol of
``robust_rl.leaderboard.protocol`` with what differs gathered here:

- **the grid** is the file's α grid for the env (each α in (0, 1]: α = 0 is the clean cell; ``check_kind_track``);
- **the adversary cell** trains the ā adversary (``robust_rl.train.takeover_adversary``), α-conditioned over the
  grid, on training seeds (``protocol.ADVERSARY_SEED``), with ``adversary_settings``;
- **the budget cells** build the suite with ``robust_rl.eval.kind_search.build_takeover_suite`` (random ā, the
  universal constant ā, the learned ā), run as protocol 4's cascade in ``CASCADE_ORDER``;
- **the effort check** re-runs the suite at the middle α with the universal search on ``EFFORT_FACTOR``× its fit
  episodes (the only search of the suite: random draws ā, the learned adversary is the same);
- **the ``threat_model`` block** records ``name, kind, suite, budgets, file, sha256`` (``threat_record``).

The rest is the main track's code: cache keys, the cascade, the score (``robust_rl.leaderboard.score``), the flags,
the validation and ``verify``. Only PR-MDP and NR-MDP have tracks (``KIND_TRACKS``), and only from protocol 4.
Where submit and the validator treat the two families of tracks apart (the ``threat_model`` and ``adversary``
blocks, the YAML round trip), the functions here answer for both.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError, short
from robust_rl.leaderboard import protocol as P

__all__ = ["KIND_TRACKS", "TAKEOVER_ADVERSARY", "QUICK_TAKEOVER_ADVERSARY", "adversary_cell", "adversary_settings",
           "adversary_want", "check_kind_track", "kind_of", "record_want", "recorded", "suite_cell", "threat_key",
           "threat_record", "train_cell"]

KIND_TRACKS = ("pr-mdp", "nr-mdp")
TAKEOVER_ADVERSARY: dict[str, Any] = {"timesteps": 200_000, "n_envs": 4, "checkpoints": 4, "select_episodes": 1,
                                      "init": "universal", "init_episodes": 2, "init_max_steps": 400}
"""The ā adversary of a full entry (``train_takeover_adversary``'s keywords; it starts at the best constant ā of the
universal search; its PPO and policy are the trainer's ``TAKEOVER_PPO`` and ``TAKEOVER_POLICY``, written into the
cell so that they are part of its key)."""
QUICK_TAKEOVER_ADVERSARY: dict[str, Any] = {"timesteps": 1_024, "n_envs": 2, "checkpoints": 2, "select_episodes": 1,
                                            "n_steps": 256, "init": "universal", "init_episodes": 1,
                                            "init_max_steps": 50}
"""A quick entry's: two PPO updates of 2 envs × 256 steps, checkpoints at 512 and 1024 steps, a start scored on one
episode's first 50 steps."""


def kind_of(threat) -> str | None:
    """The threat's ``kind`` (None for a windowed δ threat model)."""
    return getattr(threat, "kind", None)


def check_kind_track(threat, env_id: str, version: str) -> list[float]:
    """The α grid of a kind track on ``env_id`` under protocol ``version``; a one-line UserError for a kind with no
    track, a protocol before 4 or an α of 0."""
    kind = kind_of(threat)
    if kind not in KIND_TRACKS:
        raise UserError(f"threat {threat.name!r} is of kind {kind!r}, which has no leaderboard track; kind tracks "
                        f"run {' and '.join(KIND_TRACKS)} (attacks/pr-mdp.yaml, attacks/nr-mdp.yaml)")
    if not P.cascades(str(version)):
        raise UserError(f"kind tracks start at protocol 4 (the cascade and the bounded score); protocol {version} "
                        f"has none: submit {threat.name!r} under protocol {P.PROTOCOL_VERSION}")
    grid = [float(a) for a in threat.budgets_for(env_id)]
    if grid[0] <= 0.0:
        raise UserError(f"threat {threat.name!r}: alpha {grid[0]:g} in the {env_id} grid; a track's α are in (0, 1] "
                        "(α = 0 is the clean cell): remove it from budgets")
    return grid


def adversary_settings(*, quick: bool = False) -> dict[str, Any]:
    """``train_takeover_adversary``'s keywords for a full (or quick) entry: timesteps, n_envs, checkpoints,
    select_episodes, and the PPO and policy settings in full."""
    from robust_rl.train.takeover_adversary import TAKEOVER_POLICY, TAKEOVER_PPO

    how = dict(QUICK_TAKEOVER_ADVERSARY if quick else TAKEOVER_ADVERSARY)
    ppo = {**TAKEOVER_PPO, **({"n_steps": how.pop("n_steps")} if "n_steps" in how else {})}
    return {**how, "ppo_kwargs": ppo, "policy_kwargs": dict(TAKEOVER_POLICY)}


def adversary_cell(base: Mapping[str, Any], threat, grid: list[float], *, quick: bool,
                   adversary_dir: Path) -> dict[str, Any]:
    """The adversary cell of a kind track: ``base`` (the keys every cell has) plus the kind, the α grid, the seed
    and the trainer's settings (every one of them is part of the cache key)."""
    how = adversary_settings(quick=quick)
    return {**base, "cell": "adversary", "kind": "adversary", "threat_kind": kind_of(threat), "budgets": list(grid),
            "seed": P.ADVERSARY_SEED, "timesteps": how.pop("timesteps"), "trainer": how,
            "adversary": str(adversary_dir.resolve())}


def train_cell(victim, cell: Mapping[str, Any]) -> Path:
    """Run a kind track's adversary cell (in the cell's sandboxed child): the ā adversary's folder."""
    from robust_rl.train.takeover_adversary import train_takeover_adversary

    return train_takeover_adversary(victim, cell["env_id"], kind=cell["threat_kind"], alphas=cell["budgets"],
                                    timesteps=cell["timesteps"], seed=cell["seed"], out=cell["adversary"],
                                    victim_sha256=victim.model_sha256, victim_name=cell["name"], **cell["trainer"])


def suite_cell(victim, cell: Mapping[str, Any]) -> dict[str, Any]:
    """A kind track's budget or effort cell's attacks (name -> Attack), in the cell's order."""
    from robust_rl.attacks.threat import load_threat
    from robust_rl.eval.kind_search import build_takeover_suite

    return build_takeover_suite(load_threat(cell["threat"]), cell["env_id"], cell["budget"], victim=victim,
                                adversary=cell["adversary"], seed=cell["seed"], quick=cell["quick"],
                                effort=int(cell.get("factor", 1)), attacks=tuple(cell["attacks"]))


def threat_record(tm, env_id: str, *, file: str, sha256: str | None) -> dict[str, Any]:
    """The ``threat_model`` block submit writes: a kind entry's (name, kind, suite, α grid), or a windowed δ
    threat's (norms, horizon, units, suite, grid, step_budget); with the file and its sha256."""
    if kind_of(tm) is not None:
        return {"name": tm.name, "kind": tm.kind, "suite": {k: dict(v) for k, v in tm.suite.items()},
                "budgets": [float(a) for a in tm.budgets_for(env_id)], "file": file, "sha256": sha256}
    return {"name": tm.name, "spatial": tm.spatial, "temporal": tm.temporal, "horizon": tm.horizon,
            "relative": tm.relative, "suite": tm.suite, "budgets": list(tm.budgets_for(env_id)),
            "step_budget": tm.step_budget, "file": file, "sha256": sha256}


def threat_key(tm, env_id: str) -> tuple:
    """What of a threat model the cells run on ``env_id`` (a round trip through its YAML file must keep it)."""
    if kind_of(tm) is not None:
        return tm.name, tm.kind, tuple(tm.budgets_for(env_id)), tm.suite
    return tm.name, tm.spatial, tm.temporal, tm.horizon, tm.relative, tm.step_budget, tm.budgets_for(env_id), tm.suite


def record_want(threat, env_id: str) -> dict[str, Any]:
    """What an entry's ``threat_model`` block says for this threat file: ``threat_record`` without ``file`` and
    ``sha256`` (a kind block, or a windowed δ threat's norms, horizon and units)."""
    return {k: v for k, v in threat_record(threat, env_id, file="", sha256=None).items() if k not in ("file", "sha256")
            and not (kind_of(threat) is None and k == "step_budget")}


def adversary_want(threat, version: str, *, quick: bool) -> dict[str, Any]:
    """What an entry's ``adversary`` block says under protocol ``version``: the steps of the ā adversary
    (``adversary_settings``) on a kind track, of the δ adversary (``protocol.adversary_settings``, a full entry's
    overridden by the threat file's ``learned: {timesteps: N}``) otherwise; and its seed."""
    if kind_of(threat) is not None:
        return {"timesteps": adversary_settings(quick=quick)["timesteps"], "seed": P.ADVERSARY_SEED}
    learned = threat.options("learned") if "learned" in (threat.suite or {}) else {}
    how = P.adversary_settings(str(version), quick=quick)
    return {"timesteps": how["timesteps"] if quick else int(learned.get("timesteps", how["timesteps"])),
            "seed": P.ADVERSARY_SEED}


def recorded(tm: Mapping[str, Any], env_id: str) -> dict[str, Any] | None:
    """A kind entry's ``threat_model`` block as a threat-file mapping on ``env_id`` (for ``parse_threat``), or None
    when the block is not a kind block."""
    if not isinstance(tm, Mapping) or "kind" not in tm:
        return None
    if not all(k in tm for k in ("name", "kind", "suite", "budgets")):
        raise UserError(f"threat_model block {short(dict(tm), 60)} of a kind entry lacks name, kind, suite or budgets; "
                        "resubmit it")
    return {"name": tm["name"], "kind": tm["kind"], "suite": tm["suite"], "budgets": {env_id: list(tm["budgets"])}}
