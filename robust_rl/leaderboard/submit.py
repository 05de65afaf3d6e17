"""``submit``: plan a submission's cells, run them (resuming) and write its entry; ``verify``: re-run and compare.

What one cell does lives in ``robust_rl.leaderboard.cells``. The submission is untrusted. Every cell loads it
with ``robust_rl.security.safe_load.load_untrusted`` (plain-JSON ``data``, ``weights_only`` weights, our own policy
class, ``.npz`` statistics: nothing is unpickled) inside a child process under resource limits
(``robust_rl.security.sandbox.run_limited``: address space, CPU time, file size, no new privileges).
Nothing of the submission runs in the submitting process.

Cells (each cached as ``<work>/cells/<id>.json`` when it finishes, so a killed submit resumes). A cached cell
is reused only when its whole configuration matches, and that configuration is keyed on content: the model's
and the statistics' sha256, the threat file's sha256, the protocol version and the code (``code_version()``:
version and commit). A different model at the same path, an edited threat file or a new commit recomputes.
A memory agent (``prev_action``: it sees the previous executed action) is loaded with that flag in every cell,
and the flag is part of each cell's key, so a plain cell is never reused for a memory run or the reverse.

1. ``adversary``: the learned δ-adversary trained against *this* agent, budget-conditioned over the track's
   grid (``train_adversary``), on training seeds disjoint from the evaluation seeds;
2. ``clean``: the agent unattacked on the clean seeds;
3. ``budget-<B>`` per budget of the grid: ``build_suite`` (with the learned adversary) and
   ``evaluate_worst_case`` on the attack seeds.

A kind track (a threat file with ``kind:`` pr-mdp or nr-mdp) has the same cells, with the ā adversary and the
takeover suite in place of the δ ones (``robust_rl.leaderboard.kind_track``).

Cells 2 and 3 run through the sweep machinery's backends (``robust_rl.eval.sweep``): ``local`` (a process pool
of ``workers``; in-process for one) or ``ray`` (Ray tasks; on an existing cluster with ``RAY_ADDRESS`` set or
``ray_address=``). With ``progress``, the episode bar advances as the cells' children report episodes, in
process and from a local pool's workers alike.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError, short
from robust_rl.io import atomic_write, sha256_file
from robust_rl.leaderboard import kind_track as K
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.cells import (
    SANDBOX_LIMITS,
    cell_episodes,
    check_cell_seeds,
    cost_block,
    episode_bar,
    progress_to,
    run_protocol_cell,
)
from robust_rl.leaderboard.entry import DEFAULT_ROOT, load_entry, validate_entry, write_entry
from robust_rl.leaderboard.reproduce import DETERMINISTIC_FIELDS, compare_entries, reproduction  # noqa: F401
from robust_rl.leaderboard.validate import CurveCell, effort_flag_dict, protocol_attacks
from robust_rl.platform_info import platform_record

__all__ = ["submit", "verify", "run_protocol_cell", "SANDBOX_LIMITS", "compare_entries"]

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$")


# -- the parent: plan the cells, run them, assemble the entry ------------------------------------------------
def _check_inputs(model: Path, env_id: str, name: str, obs_norm: Path | None) -> None:
    if not NAME_RE.match(name):
        raise UserError(f"entry name {name!r} must be letters, digits and . _ + - (at most 100, no leading "
                         "punctuation): it becomes the file name")
    if not model.is_file():
        raise FileNotFoundError(f"no model file {str(model)!r}: pass the .zip that SB3's model.save wrote")
    if obs_norm is not None and not obs_norm.is_file():
        raise FileNotFoundError(f"no observation-statistics file {str(obs_norm)!r}: pass an .npz "
                                "(robust-rl leaderboard convert-stats vecnormalize.pkl makes one)")
    from robust_rl.leaderboard.normalise import constants

    constants(env_id)
    if obs_norm is not None and P.plan_reads_critic(P.PROTOCOL_VERSION):  # since 4 no score reads reward_std
        from robust_rl.security.safe_stats import read_obs_stats

        if read_obs_stats(obs_norm)["reward_std"] is None:
            import sys

            print(f"robust-rl: warning: {str(obs_norm)!r} has no reward_std, so the critic is read as trained on raw "
                  "rewards (plan's bootstrap); if the agent trained with VecNormalize(norm_reward=True), make the "
                  "file with `robust-rl leaderboard convert-stats`, which records it", file=sys.stderr)


def code_key() -> dict[str, Any]:
    """The code part of every cell's cache key: robust_rl's version and commit (``code_version()``)."""
    import robust_rl

    code = robust_rl.code_version()
    return {"version": code.get("version"), "commit": code.get("commit")}


def plan_cells(*, model: Path, env_id: str, algo: str, name: str, obs_norm: Path | None, threat,
               quick: bool, adversary_dir: Path, code: dict[str, Any] | None = None,
               protocol_version: str = P.PROTOCOL_VERSION,
               prev_action: bool = False) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The adversary cell and the evaluation cells (clean, one per budget) of one submission.

    Every cell's configuration (its cache key: ``robust_rl.eval.sweep.cell_finished`` reuses a cached cell only
    when it is equal) holds the sha256 of the model, the statistics and the threat file, the protocol version
    and ``code`` (default ``code_key()``), besides the paths: the same path with other content is another cell.
    ``prev_action`` (a memory agent, loaded with ``load_untrusted(prev_action=True)``) is in every cell's key."""
    seeds = P.protocol_seeds(quick=quick)
    # the threat file's digest is part of each cell's config, so an edited suite or grid never reuses a cached
    # cell computed under the old file
    threat_sha = _sha256_or_none(threat.source)
    base = {"model": str(model.resolve()), "model_sha256": sha256_file(model), "env_id": env_id, "algo": algo,
            "name": name, "obs_norm": str(obs_norm.resolve()) if obs_norm else None,
            "obs_norm_sha256": sha256_file(obs_norm) if obs_norm else None, "quick": bool(quick),
            "protocol_version": str(protocol_version), "threat_sha256": threat_sha,
            "code": dict(code) if code is not None else code_key(), "prev_action": bool(prev_action)}
    kind = K.kind_of(threat)  # a kind track (PR-MDP, NR-MDP): its grid, adversary and suite (kind_track.py)
    grid = [float(b) for b in threat.budgets_for(env_id)] if kind is None else \
        K.check_kind_track(threat, env_id, str(protocol_version))
    # the threat model's suite, plus the learned adversary trained against this entry: the protocol adds it to
    # every track (adaptive evaluation), whether or not the threat file lists it
    suite = protocol_attacks(threat)
    # protocol 4+: each budget cell (and the effort cell) runs the cascade: its attacks in CASCADE_ORDER, each on the
    # seeds whose worst case so far is above R_low (see protocol.py); protocol <= 3 cells keep their configuration
    # (and so their cache keys and numbers) as they were
    cascade = {}
    if P.cascades(str(protocol_version)):
        suite = P.cascade_attacks(suite)
        cascade = {"cascade_below": P.cascade_threshold(env_id)}
    if kind is not None:
        adversary = K.adversary_cell(base, threat, grid, quick=quick, adversary_dir=adversary_dir)
    else:
        learned = threat.options("learned") if "learned" in (threat.suite or {}) else {}
        how = P.adversary_settings(str(protocol_version), quick=quick)
        timesteps = how["timesteps"] if quick else int(learned.get("timesteps", how["timesteps"]))
        adversary = {**base, "cell": "adversary", "kind": "adversary", "budgets": grid, "horizon": threat.horizon,
                     "spatial": threat.spatial, "temporal": threat.temporal, "seed": P.ADVERSARY_SEED,
                     "timesteps": timesteps, "adversary": str(adversary_dir.resolve())}
        if P.bounded(str(protocol_version)):  # protocol 4: how it trains is part of its key (<= 3: as they were)
            adversary.update({k: how[k] for k in ("init", "select_episodes", "select_per_budget")})
    kinds = {"threat_kind": kind} if kind is not None else {}  # absent on δ tracks: their keys are unchanged
    cells = [{**base, "cell": "clean", "kind": "clean", "episodes": len(seeds["clean"]), "seed": P.SEED}]
    for b in grid:
        cells.append({**base, "cell": f"budget-{b:g}", "kind": "budget", "budget": b, "threat": threat.source
                      or threat.name, "episodes": len(seeds["attack"]),
                      "seed": P.SEED, "adversary": str(adversary_dir.resolve()), "attacks": suite, **cascade,
                      **kinds})
    if not quick:  # the effort check: the suite at EFFORT_FACTOR x effort, the middle budget, the first seeds
        b = P.effort_budget(grid)
        cells.append({**base, "cell": "effort", "kind": "effort", "budget": b, "threat": threat.source or threat.name,
                      "episodes": min(P.EFFORT_EPISODES, len(seeds["attack"])),
                      "seed": P.SEED, "factor": P.EFFORT_FACTOR, "adversary": str(adversary_dir.resolve()),
                      "attacks": suite, **cascade, **kinds})
    return adversary, cells


def _effort_result(done: dict[str, Any], effort_cell: dict[str, Any]) -> tuple[dict[str, Any], list[dict]]:
    """The entry's ``effort`` block and its flag (if the worst case moved), from the finished cells."""
    import numpy as np

    from robust_rl.eval.flags import EFFORT_TOLERANCE, effort_moved

    more = done[effort_cell["cell"]]["result"]
    base = done[f"budget-{effort_cell['budget']:g}"]["result"]
    n = len(more["seeds"])
    if list(base["seeds"][:n]) != list(more["seeds"]):
        raise ValueError(f"effort cell seeds {more['seeds']} are not the first {n} attack seeds")
    # protocol 4's cascade leaves None where it skipped a seed (None -> NaN: the minimum over the attacks that ran)
    w0 = np.nanmin(np.array([r[:n] for r in base["attacks"].values()], dtype=float), axis=0)
    w1 = np.nanmin(np.array(list(more["attacks"].values()), dtype=float), axis=0)
    m0, m1 = float(w0.mean()), float(w1.mean())
    moved = effort_moved(m0, m1)
    block = {"budget": float(effort_cell["budget"]), "factor": int(effort_cell["factor"]), "seeds": more["seeds"],
             "worst": m0, "worst_more_effort": m1, "moved": bool(moved), "tolerance": EFFORT_TOLERANCE,
             "attacks_more_effort": {k: _ran_mean(v) for k, v in more["attacks"].items()}}
    flags = [] if not moved else [effort_flag_dict(effort_cell["budget"], effort_cell["factor"], n, m0, m1)]
    return block, flags


def _ran_mean(returns: list) -> float | None:
    """The mean of an attack's returns over the seeds it ran on (None: it ran on none)."""
    import numpy as np

    ran = [r for r in returns if r is not None]
    return float(np.mean(ran)) if ran else None


def _sha256_or_none(source) -> str | None:
    """sha256 of a threat model's file (``attacks/<file>`` resolves to the shipped folder from any directory)."""
    from robust_rl.attacks.threat import default_folder

    if not source:
        return None
    path = Path(source)
    if not path.is_file() and path.parent == Path("attacks"):
        path = default_folder() / path.name
    return sha256_file(path) if path.is_file() else None


_Curve = CurveCell  # what curve_flags reads of a finished budget cell (the name older code imports)


def _strip_paths(obj: Any, work: Path) -> Any:
    """``obj`` with this machine's cell-cache paths (the trained adversary's folder) made relative to it."""
    root = str(work.resolve())
    if isinstance(obj, str) and obj.startswith(root):
        return "<work>" + obj[len(root):]
    if isinstance(obj, dict):
        return {k: _strip_paths(v, work) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_strip_paths(v, work) for v in obj]
    return obj


def _rel(path: Path | None) -> str | None:
    """``path`` relative to the working directory when it lies below it, else its file name (no machine paths)."""
    if path is None:
        return None
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return path.name


def _versions() -> dict[str, str]:
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    import robust_rl

    return {"robust_rl": robust_rl.__version__, "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__, "torch": torch.__version__, "numpy": numpy.__version__}


def _threat_file(tm, work: Path) -> Path:
    """``tm`` written as a threat file under ``<work>/threat/`` (the cells' children load their suite from a
    file), unchanged when it already holds that content."""
    import yaml

    path = work / "threat" / f"{tm.name}.yaml"
    text = yaml.safe_dump(tm.to_dict(), sort_keys=False)
    if not path.is_file() or path.read_text() != text:
        atomic_write(path, text, mkdir=True)
    return path


def submit(model: str | Path, *, env_id: str, algo: str, name: str, obs_norm: str | Path | None = None,
           threat=P.DEFAULT_THREAT, quick: bool = False, out: str | Path = DEFAULT_ROOT,
           backend: str = "local", workers: int = 1, work_dir: str | Path | None = None,
           ray_address: str | None = None, progress: bool = False, protocol_version: str = P.PROTOCOL_VERSION,
           provenance: str | Path | None = None, allow_dirty: bool = False, prev_action: bool = False,
           _threat_record: dict[str, Any] | None = None) -> Path:
    """Run the protocol on ``model`` for the track ``env_id × threat`` and write the entry; returns its path.

    ``threat``: a threat file or name (``attacks/<name>.yaml``), or a ThreatModel (written to
    ``<work>/threat/<name>.yaml`` for the cells). ``protocol_version``: the protocol the cells run under — the
    current one for a submission; ``verify`` passes an older entry's own version, so that the entry is re-run
    under the rules it was made with. ``provenance``: a YAML/JSON file with ``training`` and ``claimed``
    (``robust_rl.leaderboard.provenance.read_provenance``); without one, a zoo agent's training comes from its
    card. A full (non-quick) submission from a tree with uncommitted changes is refused unless ``allow_dirty``
    (the entry records ``dirty: true`` and is never ranked). ``prev_action``: a memory agent, trained seeing
    the previous executed action (``robust_rl.envs.prev_action``): every cell loads it with that wrapper, and the
    entry records ``prev_action: true`` (the key is absent for other agents). ``_threat_record``: the
    ``threat_model`` block to write instead of this file's (``verify`` re-runs under an entry's recorded block
    and keeps it)."""
    import robust_rl
    from robust_rl.attacks.kinds import KindThreat
    from robust_rl.attacks.threat import ThreatModel, load_threat
    from robust_rl.eval.flags import curve_flags
    from robust_rl.eval.sweep import ProgressBars, cell_finished, run_pool, run_ray
    from robust_rl.leaderboard.provenance import check_clean_tree, read_provenance, training_from_zoo

    model, obs_norm = Path(model), Path(obs_norm) if obs_norm is not None else None
    _check_inputs(model, env_id, name, obs_norm)
    if backend not in ("local", "ray"):
        raise UserError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    info = robust_rl.code_version()
    check_clean_tree(info, quick=quick, allow_dirty=allow_dirty)
    prov = read_provenance(provenance) if provenance is not None else {"training": None, "claimed": None}
    given = threat if isinstance(threat, ThreatModel | KindThreat) else None
    tm = given if given is not None else load_threat(threat)
    if K.kind_of(tm) is not None:  # before its grid is read: a kind without a track is one line
        K.check_kind_track(tm, env_id, str(protocol_version))
    track = P.track_name(env_id, tm.name)
    work = Path(work_dir) if work_dir is not None else Path("runs") / "leaderboard" / track / name
    for folder in (work, work / "cells", Path(out)):
        if folder.exists() and not folder.is_dir():
            raise UserError(f"{short(str(folder))} is a file, not a folder; pass a folder for "
                            f"{'--out' if folder == Path(out) else '--work-dir'} (it is created if missing)")
    grid = [float(b) for b in tm.budgets_for(env_id)]
    for row in (prov["claimed"] or {}).get("worst", []):
        if row["budget"] not in grid:
            raise UserError(f"{provenance}: claimed.worst has the budget {row['budget']:g}, not one of the track's "
                            f"grid {grid}; claim numbers at the track's budgets")
    (work / "cells").mkdir(parents=True, exist_ok=True)
    if given is not None:  # the cells' children read their suite from a file: give them this one
        tm = load_threat(_threat_file(given, work))
        if K.threat_key(tm, env_id) != K.threat_key(given, env_id):
            raise ValueError(f"the threat model {given.name!r} does not survive a round trip through its YAML file")
    code = {"version": info.get("version"), "commit": info.get("commit")}  # as code_key(), read once
    adversary, cells = plan_cells(model=model, env_id=env_id, algo=algo, name=name, obs_norm=obs_norm, threat=tm,
                                  quick=quick, adversary_dir=work / "adversary", code=code,
                                  protocol_version=str(protocol_version), prev_action=bool(prev_action))
    training = prov["training"] or training_from_zoo(adversary["model_sha256"])
    t0 = time.perf_counter()
    if not cell_finished(work, adversary):  # every budget cell needs it: train it first
        if backend == "ray":
            run_ray([adversary], work, 1, ProgressBars(False, 1, 0, 0), ray_address, fn=run_protocol_cell)
        else:
            run_protocol_cell(adversary, str(work))
    todo = [c for c in cells if not cell_finished(work, c)]
    bars = ProgressBars(progress, len(cells), len(cells) - len(todo), sum(cell_episodes(c) for c in todo))
    try:
        if backend == "ray" and todo:
            run_ray(todo, work, workers, bars, ray_address, fn=run_protocol_cell)
        elif workers > 1 and todo:  # each worker's cells report to the bar through sweep.worker_progress
            run_pool(todo, work, workers, bars, fn=run_protocol_cell)
        else:
            for c in todo:  # in-process: each cell's child advances the episode bar as it goes
                with progress_to(episode_bar(bars)):
                    run_protocol_cell(c, str(work))
                bars.cell_done()
    finally:
        bars.close()
    done = {c["cell"]: json.loads((work / "cells" / f"{c['cell']}.json").read_text()) for c in [adversary, *cells]}
    for c in [adversary, *cells]:  # a cell file replaced while the pool ran: recompute rather than trust it
        if done[c["cell"]].get("config") != json.loads(json.dumps(c, default=float)):
            raise UserError(f"cell {c['cell']!r} in {short(str(work))} was written for another configuration "
                            "(another model, threat file or code) while this submit ran; rerun it")
    model_sha, stats_sha = adversary["model_sha256"], adversary["obs_norm_sha256"]
    if sha256_file(model) != model_sha or (obs_norm is not None and sha256_file(obs_norm) != stats_sha):
        raise UserError(f"{short(str(model))} or its statistics changed while this submit ran; leave the submitted "
                        "files alone and rerun")
    seeds = P.protocol_seeds(quick=quick)
    clean = done["clean"]["result"]
    budget_cells = [c for c in cells if c["kind"] == "budget"]
    effort_cells = [c for c in cells if c["kind"] == "effort"]
    check_cell_seeds([clean] + [done[c["cell"]]["result"] for c in budget_cells],
                     [seeds["clean"]] + [seeds["attack"]] * len(budget_cells))
    curve = [(c["budget"], CurveCell(done[c["cell"]]["result"])) for c in budget_cells]
    flags = curve_flags(curve, env_id=env_id, weak_rule=P.weak_rule(protocol_version))
    effort = None
    if effort_cells:
        effort, effort_flags = _effort_result(done, effort_cells[0])
        flags += effort_flags
    code = info
    record = K.threat_record(tm, env_id, file=f"attacks/{Path(tm.source).name}", sha256=_sha256_or_none(tm.source))
    if _threat_record is not None:
        record = json.loads(json.dumps(_threat_record))
    memory = {"prev_action": True} if prev_action else {}  # absent for other agents: their entries are unchanged
    entry = P.assemble_entry(
        name=name, env_id=env_id, algo=algo, threat=tm.name, model_sha256=model_sha,
        obs_norm_sha256=stats_sha, quick=quick, seeds=seeds,
        clean_returns=clean["returns"],
        cells=[{"budget": c["budget"], "attacks": done[c["cell"]]["result"]["attacks"]} for c in budget_cells],
        flags=flags, versions=_versions(), commit=code.get("commit"), protocol_version=str(protocol_version),
        extra={"threat_model": record,
               "adversary": {"timesteps": adversary["timesteps"], "seed": adversary["seed"]},
               "effort": effort,
               "attack_configs": {f"{c['budget']:g}": _strip_paths(done[c["cell"]]["result"].get("configs", {}),
                                                                 work)
                                  for c in budget_cells},
               "cost": cost_block(done, t0, backend, workers),
               "dirty": code.get("dirty"), "submission": {"model": _rel(model), "obs_norm": _rel(obs_norm)},
               "platform": platform_record(),
               "training": training, "claimed": prov["claimed"], "external_evaluations": [], **memory})
    return write_entry(entry, out, threat=tm)


def verify(entry_path: str | Path, *, model: str | Path, obs_norm: str | Path | None = None,
           backend: str = "local", workers: int = 1, work_dir: str | Path | None = None,
           progress: bool = False) -> dict[str, Any]:
    """Re-run the entry's protocol on ``model`` (whose sha256 must match) and compare: bit for bit where the
    entry's platform is this one, statistically elsewhere (``robust_rl.leaderboard.reproduce.reproduction``).

    The re-run uses the threat model the entry records (its ``threat_model`` block: norms, horizon, suite, grid;
    ``provenance.recorded_threat``), not the threat file as it is now, so an entry stays verifiable after its
    file changes; the re-run's ``threat_model`` block is the recorded one. An entry without that block is
    re-run under the shipped file, and refused when that file no longer gives the entry's grid and attacks. An
    entry with ``prev_action: true`` is re-run as a memory agent."""
    from robust_rl.leaderboard import validate as V
    from robust_rl.leaderboard.entry import read_entry
    from robust_rl.leaderboard.provenance import recorded_threat

    entry_path = Path(entry_path)
    pre = read_entry(entry_path)  # schema and arithmetic; the threat file is not read yet
    try:
        current = V.known_threat(pre["threat"], pre.get("protocol_version"))
    except UserError:
        current = None
    tm = recorded_threat(pre, step_budget=getattr(current, "step_budget", None))  # (a kind threat has none)
    if tm is None:
        if current is None:
            raise UserError(f"{entry_path}: records no threat_model block and {short(pre['threat'])} is not a shipped "
                            "threat model; there is nothing to re-run it under: resubmit it")
        have = ([float(c["budget"]) for c in pre["budgets"]], {a for c in pre["budgets"] for a in c["attacks"]})
        want = ([float(b) for b in current.budgets_for(pre["env"])] if pre["env"] in current.budgets else None,
                set(V.protocol_attacks(current)))
        if have != want:
            raise UserError(f"{entry_path}: records no threat_model block, and the threat file {current.source!r} "
                            "no longer gives its grid and attacks (it changed since this entry was made); resubmit "
                            "instead of verifying")
    old = load_entry(entry_path, threat=tm)
    if sha256_file(model) != old["model_sha256"]:
        raise UserError(f"model {str(model)!r} has sha256 {sha256_file(model)[:12]}..., the entry was made from "
                         f"{old['model_sha256'][:12]}...: pass the submitted file")
    import tempfile

    with tempfile.TemporaryDirectory(prefix="robust-rl-verify-") as tmp:
        path = submit(model, env_id=old["env"], algo=old["algo"], name=old["name"], obs_norm=obs_norm,
                      protocol_version=old["protocol_version"], threat=tm if tm is not None else old["threat"],
                      quick=old["quick"], out=Path(tmp) / "out", backend=backend, workers=workers,
                      work_dir=work_dir or Path(tmp) / "work", progress=progress, allow_dirty=True,
                      prev_action=old.get("prev_action") is True,
                      _threat_record=old.get("threat_model") if tm is not None else None)
        new = validate_entry(json.loads(path.read_text()))
    return reproduction(old, new)
