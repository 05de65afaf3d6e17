"""The report's video: a GIF of each agent's worst attacked episode, filmed on demand from the sweep's own cell.

``report(DIR, video=True)`` (``robust-rl report DIR --video``) calls :func:`worst_episode_video` once per
(agent, env). It picks the attacked episode with the lowest return in ``results.csv``, rebuilds its victim and
attack from the cell that ``sweep.json`` lists (as the sweep built them), and films that episode with
:func:`robust_rl.report.video.record_attack_video` beside the nominal episode of the same seed. The GIF, an MP4
and a JSON of what was filmed are kept in ``DIR/videos/``: a rerun of the report with the same cell, seed and
settings reuses them instead of filming again. Anything missing (imageio, the agent's file, the cell) becomes a
note in the report rather than an error.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from robust_rl.errors import UserError

__all__ = ["worst_episode_video"]


def _label(cell: dict[str, Any]) -> str:
    if cell["attack"] == "las":
        return f"LAS ({cell['spatial']}, {cell['temporal']}) B = {cell['budget']:g}, H = {cell['horizon']}"
    return f"{cell['attack']} ({cell['spatial']}) b = {cell['step_budget']:g} (B = {cell['budget']:g}, " \
           f"H = {cell['horizon']})"


def _cached(meta_path: Path, want: dict[str, Any]) -> bool:
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    gif = meta_path.with_suffix(".gif")
    return gif.is_file() and all(meta.get(k) == v for k, v in want.items())


def worst_episode_video(doc, slug: str, d: pd.DataFrame, manifest: dict[str, Any], sweep_dir: str | Path, *,
                        max_steps: int | None = 300, size: int = 160, fps: float = 30.0, gif_every: int = 2) -> None:
    """Add to ``doc`` a section with the GIF of the worst attacked episode among the rows ``d`` (one agent on
    one env); ``max_steps`` caps the filmed episode (None: the whole episode), ``size`` the rows of each half,
    ``gif_every`` keeps every k-th frame in the GIF (the report embeds it; the MP4 beside it has every frame)."""
    from robust_rl.report.video import _imageio, _jsonable, record_attack_video

    doc.add("h", 3, "Worst attacked episode")
    attacked = d[d["attack"] != "none"]
    if attacked.empty:
        doc.add("note", "No attacked episodes: no video.")
        return
    row = attacked.loc[attacked["return"].idxmin()]
    cell = next((c for c in manifest.get("cells", []) if c.get("cell") == row["cell"]), None)
    if cell is None:
        doc.add("note", f"sweep.json does not list cell `{row['cell']}`: the worst episode cannot be filmed.")
        return
    try:
        _imageio(("gif", "mp4"))
    except UserError as e:
        doc.add("note", f"No video: {e}.")
        return
    from robust_rl.eval.evaluate import episode_seeds
    from robust_rl.eval.sweep import cell_attack

    episode, seed = int(row["episode"]), int(row["seed"])
    if episode_seeds(int(cell["seed"]), episode + 1)[episode] != seed:
        doc.add("note", f"Episode {episode} of cell `{row['cell']}` has seed {seed}, not the one its cell's seed "
                "gives: results.csv and sweep.json disagree; no video.")
        return
    caps = [c for c in (cell.get("max_steps"), max_steps) if c is not None]
    cap = min(caps) if caps else None
    attack = cell_attack(cell)
    stem = f"worst_{slug}"
    out = Path(sweep_dir) / "videos"
    want = json.loads(json.dumps({"episode_seed": seed, "max_steps": cap, "size": size, "gif_every": gif_every,
                                  "agent": cell["agent"],
                                  "attack": attack.config(), "deterministic": bool(cell["deterministic"])},
                                 default=_jsonable))
    if not _cached(out / f"{stem}.json", want):
        from robust_rl.agents import load_agent

        try:
            victim = load_agent(cell["agent_path"], cell["algo"])
        except (UserError, OSError) as e:
            doc.add("note", f"No video: agent `{cell['agent_path']}` could not be loaded ({e}).")
            return
        record_attack_video(victim, cell["env_id"], attack, seed=int(cell["seed"]), episode=episode,
                            out_dir=out, max_steps=cap, fps=fps, size=size, formats=("gif", "mp4"), gif_every=gif_every,
                            deterministic=bool(cell["deterministic"]), agent_name=cell["agent"], stem=stem)
    meta = json.loads((out / f"{stem}.json").read_text())
    nominal = d[(d["attack"] == "none") & (d["seed"] == seed)]["return"]
    nominal_text = f", nominal {float(nominal.iloc[0]):.1f} on the same seed" if len(nominal) else ""
    shown = meta["attacked"]
    length = int(row["length"])
    if shown["length"] < length:
        replay = f"The video shows its first {shown['length']} of {length} steps."
    elif abs(shown["return"] - float(row["return"])) <= 1e-6 * max(1.0, abs(float(row["return"]))):
        replay = "Filmed alone, the episode replays the sweep's return exactly."
    else:
        replay = (f"Filmed alone it returns {shown['return']:.1f}: the sweep ran it in a batch, and random draws "
                  "(LAS's random start, sampled actions) are made per batch.")
    name = f"worst_episode_{slug}.gif"
    doc.figs[name] = (out / f"{stem}.gif").read_bytes()
    doc.add("img", name, doc.figs[name],
            f"{_label(cell)}, episode seed {seed}: return {float(row['return']):.1f} in the sweep{nominal_text}. "
            f"Left nominal, right attacked, on the same seed; bars: δ_t per actuator "
            f"({', '.join(meta['actuators'])}), a full bar is the budget ({meta['delta_scale']:g}). {replay}")
