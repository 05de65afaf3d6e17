"""How far a zoo replay moves from its card when only floating-point rounding changes, and how far real bugs move it.

For each zoo agent, the card's first ``--episodes`` episodes (its eval seeds, its 16-env batch layout) are
replayed here and compared with the card episode by episode (``d_i = replay_i - card_i``) under:

- ``this_machine``: the card's own layout and forward pass, on this machine. Where this machine's processor or
  libraries differ from the card's (``robust_rl.platform_info``), this is the real change of platform;
- ``layout_8``: 8 envs stepped together instead of 16 (float32 products round differently per batch size);
- ``other_forward``: SB3's torch forward instead of the numpy twin, or the other way round;
- ``jitter``: every observation scaled by 1 + 1e-6 (``robust_rl.agents.zoo_card.jittered_victim``); the seeds
  sets the agent's per-seed tolerance, and the seeds it moves beyond that are *chaotic* (``chaos_probe``): the
  per-seed check skips them;

and two mutants that the zoo check must catch:

- ``no_obs_norm``: observation normalisation left out (agents that have statistics);
- ``shifted_seeds``: the right agent on the wrong episode seeds (seed + 1000).

Per condition it reports, with the env's normalisation range ``R_ref - R_low`` as the unit, the largest and the
median |d_i|, the fraction of seeds (all, and the stable ones) within the tolerance of
``robust_rl.agents.zoo_card.replay_agreement``, and whether that check passes (it must for the first four, and
must not for the mutants). Run:

    python benchmarks/platform_spread.py [--all] [--episodes 16] [--out benchmarks/results/platform_spread.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from robust_rl.agents import load_agent
from robust_rl.agents.zoo import ZOO_DIR, zoo_names
from robust_rl.agents.zoo_card import chaos_probe, jittered_victim, replay_agreement
from robust_rl.eval import evaluate
from robust_rl.leaderboard.normalise import constants
from robust_rl.platform_info import describe_differences, platform_record

REPLAY_EPISODES = 16  # the card's first batch, as tests/test_zoo.py replays it
CHEAP = {"ppo-LunarLanderContinuous-v3", "ppo-las-LunarLanderContinuous-v3", "ddqn-LunarLanderContinuous-v3",
         "ddqn-las-LunarLanderContinuous-v3", "ppo-Hopper-v5"}  # the zoo test's default (non-expensive) agents


def _returns(victim, card, episodes, *, n_envs=16, seed_offset=0):
    res = evaluate(victim, card["env_id"], None, episodes=episodes, seed=card["eval_seed"] + seed_offset,
                   n_envs=n_envs)
    return np.asarray(res.returns, dtype=float)


def measure(name: str, episodes: int) -> dict:
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    expected = np.asarray(card["returns"][:episodes], dtype=float)
    lo, ref = constants(card["env_id"])["r_low"], constants(card["env_id"])["r_ref"]
    unit = ref - lo
    victim = load_agent(f"zoo:{name}")
    fast = getattr(victim, "_fast", None)
    conditions = {"this_machine": _returns(victim, card, episodes), "layout_8": _returns(victim, card, episodes,
                                                                                           n_envs=8)}
    if fast is not None:
        victim._fast = None
        conditions["other_forward"] = _returns(victim, card, episodes)
        victim._fast = fast
    conditions["jitter"] = _returns(jittered_victim(victim), card, episodes)
    probe = chaos_probe(conditions["this_machine"], conditions["jitter"], unit)
    chaotic = probe["chaotic"]
    conditions["shifted_seeds"] = _returns(victim, card, episodes, seed_offset=1000)
    if victim.normalizer is not None:
        norm, victim.normalizer = victim.normalizer, None
        conditions["no_obs_norm"] = _returns(victim, card, episodes)
        victim.normalizer = norm
    out = {"env_id": card["env_id"], "unit": unit, "card_platform": describe_differences(card.get("platform")),
           "chaotic_seeds": int(chaotic.sum()), "seed_tol": probe["tolerance"],
           "card": expected.tolist(), "replays": {k: v.tolist() for k, v in conditions.items()}, "conditions": {}}
    for key, got in conditions.items():
        d = np.abs(got - expected) / unit
        plain = replay_agreement(got, expected, unit)
        verdict = replay_agreement(got, expected, unit, chaotic=chaotic, seed_tol=probe["tolerance"])
        out["conditions"][key] = {"max_abs_d": float(d.max()), "median_abs_d": float(np.median(d)),
                    "within_tol_all_seeds": plain["within"], "within_tol_stable_seeds": verdict["within"],
                    "mean_shift": verdict["mean_shift"], "mean_ok": verdict["mean_ok"], "passes": verdict["ok"]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="every zoo agent (default: the test's cheap ones)")
    ap.add_argument("--episodes", type=int, default=REPLAY_EPISODES)
    ap.add_argument("--agents", nargs="*", default=[], help="more zoo agents besides the cheap ones")
    ap.add_argument("--out", default="benchmarks/results/platform_spread.json")
    args = ap.parse_args()
    names = zoo_names() if args.all else [n for n in zoo_names() if n in CHEAP or n in args.agents]
    t0 = time.time()
    rows = {}
    for name in names:
        rows[name] = measure(name, args.episodes)
        r = rows[name]
        print(f"{name:40s} chaotic {r['chaotic_seeds']:2d} " + "  ".join(
            f"{k} {v['max_abs_d']:.1e} {'ok' if v['passes'] else 'FAIL'}" for k, v in r["conditions"].items()),
            flush=True)
    Path(args.out).write_text(json.dumps({"platform": platform_record(), "episodes": args.episodes,
                                          "wall_s": round(time.time() - t0, 1), "agents": rows}, indent=1) + "\n")
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
