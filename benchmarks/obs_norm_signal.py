"""Which signal tells a zip trained on normalised observations from one trained on raw ones, measured on the zoo.

For each of the zoo's agents (the normalised ones are those with a ``vecnormalize.pkl`` in their zoo folder) it
records both signals of ``robust_rl.agents.norm_check``:

- ``training_state``: what SB3's saved ``_last_obs`` / ``_last_original_obs`` say (True / False / None: an
  off-policy model, whose state reads the same either way);
- ``ratio``: the first layer's rms pre-activation over raw observations (8 resets + up to 50 random-action
  steps each) over its rms on standard-normal inputs, and for reference ``ratio_normalised``, the same over
  the raw observations normalised with the agent's own statistics (normalised agents only);

``decision``, what ``normalisation_evidence`` (the warning's test) concludes; and the margin of the ratio: the
largest raw-trained value, the smallest normalised one, their quotient and how far ``RATIO_THRESHOLD`` sits from
each. Run (about ten seconds on one core):

    python benchmarks/obs_norm_signal.py [--out benchmarks/results/obs_norm_signal.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def measure() -> dict:
    import torch

    from robust_rl.agents import load_agent
    from robust_rl.agents.norm_check import (
        RATIO_THRESHOLD,
        normalisation_evidence,
        preactivation_ratio,
        raw_observations,
        training_state_says,
    )
    from robust_rl.agents.zoo import ZOO_DIR, zoo_names

    torch.set_num_threads(1)
    rows = []
    for name in zoo_names():
        t0 = time.perf_counter()
        card = json.loads((ZOO_DIR / name / "card.json").read_text())
        victim = load_agent(f"zoo:{name}")
        env_id = victim.env_id or card["env_id"]
        raw = raw_observations(env_id)
        ratio = preactivation_ratio(victim.policy, raw)
        ref = None
        if victim.normalizer is not None:
            normalised = victim.normalizer(raw).astype(np.float64)
            ref = _ratio_on(victim.policy, normalised, raw)
        rows.append({"agent": name, "algo": victim.algo, "env_id": env_id,
                     "normalised": (ZOO_DIR / name / "vecnormalize.pkl").is_file(),
                     "training_state": training_state_says(victim.model), "ratio": round(ratio, 4),
                     "decision": normalisation_evidence(victim.model, env_id)["normalised"],
                     "ratio_normalised": None if ref is None else round(ref, 4), "raw_observations": len(raw),
                     "wall_s": round(time.perf_counter() - t0, 2)})
        print(json.dumps(rows[-1]), flush=True)
    raw_max = max(r["ratio"] for r in rows if not r["normalised"])
    norm_min = min(r["ratio"] for r in rows if r["normalised"])
    return {"agents": rows,
            "training_state": {"right": sum(r["training_state"] == r["normalised"] for r in rows),
                               "wrong": sum(r["training_state"] is (not r["normalised"]) for r in rows),
                               "cannot_tell": sum(r["training_state"] is None for r in rows), "of": len(rows)},
            "decision": {"right": sum(r["decision"] == r["normalised"] for r in rows), "of": len(rows)},
            "ratio": {"raw_max": raw_max, "normalised_min": norm_min, "separates": raw_max < norm_min,
                      "gap_factor": round(norm_min / raw_max, 3), "threshold": RATIO_THRESHOLD,
                      "threshold_over_raw_max": round(RATIO_THRESHOLD / raw_max, 3),
                      "normalised_min_over_threshold": round(norm_min / RATIO_THRESHOLD, 3)}}


def _ratio_on(policy, normalised: np.ndarray, raw: np.ndarray) -> float:
    """rms pre-activation on the normalised observations, over the same standard-normal reference."""
    from robust_rl.agents.norm_check import first_layer

    W, b = first_layer(policy, raw.shape[1])
    unit = np.random.default_rng(0).normal(size=(2000, raw.shape[1]))
    return float(np.sqrt(np.mean((normalised @ W.T + b) ** 2)) / np.sqrt(np.mean((unit @ W.T + b) ** 2)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/results/obs_norm_signal.json")
    args = p.parse_args()
    res = measure()
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "agents"}, indent=1))


if __name__ == "__main__":
    main()
