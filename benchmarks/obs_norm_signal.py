"""Which signal tells a zip trained on normalised observations from one trained on raw ones, measured.

Three measurements, for ``robust_rl.agents.norm_check`` (the check behind the missing-statistics warning):

- ``zoo``: each zoo agent (normalised = a ``vecnormalize.pkl`` in its zoo folder): what SB3's saved training
  state says (``training_state``: True / False / None), the one-step jump of off-policy models (``jump``), the
  first layer's pre-activation ratio (``ratio``: rms of W x + b over raw observations / over standard-normal
  inputs; ``ratio_normalised``: the same on the observations normalised with the agent's statistics), and the
  ``decision`` that ``normalisation_evidence`` reaches;
- ``off_policy``: SAC trained briefly (random actions, no gradient step: only the training state matters) with
  and without VecNormalize on six envs, one and four envs, several lengths: the one-step jump of each, against
  ``JUMP_THRESHOLD``;
- ``untrained_ratio``: the pre-activation ratio of untrained SAC and PPO networks, the control that shows what
  that ratio measures (the env's raw observation scale).

Run (a couple of minutes on one core):

    python benchmarks/obs_norm_signal.py [--out benchmarks/results/obs_norm_signal.json]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

ENVS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "LunarLanderContinuous-v3", "BipedalWalker-v3", "Pendulum-v1")
RUNS = ((1, 300, 0), (1, 777, 1), (4, 1000, 2))  # (n_envs, timesteps, seed)


def _ratio_on(policy, obs: np.ndarray) -> float:
    from robust_rl.agents.norm_check import preactivation_ratio

    return preactivation_ratio(policy, obs)


def zoo() -> list[dict]:
    from robust_rl.agents import load_agent
    from robust_rl.agents.norm_check import normalisation_evidence, one_step_jump, random_rollouts, training_state_says
    from robust_rl.agents.zoo import ZOO_DIR, zoo_names

    rows = []
    for name in zoo_names():
        t0 = time.perf_counter()
        card = json.loads((ZOO_DIR / name / "card.json").read_text())
        victim = load_agent(f"zoo:{name}")
        env_id = victim.env_id or card["env_id"]
        rollouts = random_rollouts(env_id)
        raw = np.concatenate(rollouts)
        ref = None if victim.normalizer is None else _ratio_on(victim.policy, victim.normalizer(raw).astype(float))
        jump = one_step_jump(victim.model, rollouts) if victim.algo == "ddqn" else None
        rows.append({"agent": name, "algo": victim.algo, "env_id": env_id,
                     "normalised": (ZOO_DIR / name / "vecnormalize.pkl").is_file(),
                     "training_state": training_state_says(victim.model),
                     "jump": None if jump is None else round(jump, 4),
                     "decision": normalisation_evidence(victim.model, env_id)["normalised"],
                     "ratio": round(_ratio_on(victim.policy, raw), 4),
                     "ratio_normalised": None if ref is None else round(ref, 4),
                     "wall_s": round(time.perf_counter() - t0, 2)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def off_policy() -> list[dict]:
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from robust_rl.agents.norm_check import one_step_jump, random_rollouts

    rows = []
    for env_id in ENVS:
        rollouts = random_rollouts(env_id)
        for normalised in (False, True):
            for n_envs, steps, seed in RUNS:
                env = DummyVecEnv([lambda env_id=env_id: gym.make(env_id)] * n_envs)
                if normalised:
                    env = VecNormalize(env, norm_reward=False)
                model = SAC("MlpPolicy", env, seed=seed, device="cpu", learning_starts=10**6, buffer_size=2000)
                model.learn(steps)
                rows.append({"env_id": env_id, "normalised": normalised, "n_envs": n_envs, "timesteps": steps,
                             "seed": seed, "jump": round(one_step_jump(model, rollouts), 4)})
                env.close()
        print(json.dumps([r for r in rows if r["env_id"] == env_id]), flush=True)
    return rows


def untrained_ratio() -> list[dict]:
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC

    from robust_rl.agents.norm_check import random_rollouts

    rows = []
    for env_id in ENVS:
        raw = np.concatenate(random_rollouts(env_id))
        for cls in (SAC, PPO):
            model = cls("MlpPolicy", gym.make(env_id), seed=0, device="cpu",
                        **({"buffer_size": 10} if cls is SAC else {}))
            rows.append({"env_id": env_id, "algo": cls.__name__.lower(),
                         "ratio": round(_ratio_on(model.policy, raw), 4)})
    print(json.dumps(rows), flush=True)
    return rows


def measure() -> dict:
    import torch

    from robust_rl.agents.norm_check import JUMP_THRESHOLD

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    z, o, u = zoo(), off_policy(), untrained_ratio()
    raw_jumps = [r["jump"] for r in o if not r["normalised"]] + [r["jump"] for r in z if r["jump"] is not None]
    norm_jumps = [r["jump"] for r in o if r["normalised"]]
    return {
        "zoo": z, "off_policy": o, "untrained_ratio": u,
        "summary": {
            "zoo_decision_right": sum(r["decision"] == r["normalised"] for r in z), "zoo_agents": len(z),
            "zoo_training_state": {"right": sum(r["training_state"] == r["normalised"] for r in z),
                                   "wrong": sum(r["training_state"] is (not r["normalised"]) for r in z),
                                   "cannot_tell": sum(r["training_state"] is None for r in z)},
            "jump_threshold": JUMP_THRESHOLD, "raw_jump_max": max(raw_jumps),
            "threshold_over_raw_jump_max": round(JUMP_THRESHOLD / max(raw_jumps), 3),
            "false_alarms": sum(j > JUMP_THRESHOLD for j in raw_jumps), "raw_models": len(raw_jumps),
            "normalised_detected": sum(j > JUMP_THRESHOLD for j in norm_jumps), "normalised_models": len(norm_jumps),
            "normalised_missed_envs": sorted({r["env_id"] for r in o if r["normalised"]
                                              and r["jump"] <= JUMP_THRESHOLD}),
            "zoo_ratio_raw_max": max(r["ratio"] for r in z if not r["normalised"]),
            "zoo_ratio_normalised_min": min(r["ratio"] for r in z if r["normalised"]),
            "untrained_ratio_range": [min(r["ratio"] for r in u), max(r["ratio"] for r in u)],
        }}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/results/obs_norm_signal.json")
    args = p.parse_args()
    res = measure()
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["summary"], indent=1))


if __name__ == "__main__":
    main()
