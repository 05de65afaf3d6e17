"""Rollouts inside env servers: the numpy policy twin, closed-loop candidates and LAS's nominal look-ahead give
exactly what stepping forked copies from the main process gives."""

from __future__ import annotations

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.policy_spec import policy_spec
from robust_rl.envs import make_env
from robust_rl.envs._numpy_loop import policy_forward
from robust_rl.envs.rollout import _forks, closed_loop, nominal_rollouts
from robust_rl.envs.snapshot import exact_layer
from robust_rl.eval import evaluate

LANDER = "LunarLanderContinuous-v3"


@pytest.fixture(scope="module")
def lander():
    return load_agent(f"zoo:ppo-{LANDER}")


@pytest.mark.parametrize("agent, env_id", [("ppo-Hopper-v5", "Hopper-v5"), (f"ppo-{LANDER}", LANDER)])
def test_policy_spec_is_the_victims_forward_pass_bit_for_bit(agent, env_id):
    victim = load_agent(f"zoo:{agent}")  # Hopper: with VecNormalize statistics
    env = make_env(env_id)
    obs = env.reset(seed=0)[0]
    batch = np.stack([obs + 0.05 * i for i in range(6)]).astype(obs.dtype)
    spec = policy_spec(victim)
    np.testing.assert_array_equal(policy_forward(spec, batch), victim.act_and_params(batch)[0])
    assert policy_spec(victim, deterministic=False) is None
    env.close()


def test_candidate_rollouts_in_the_server_equal_forked_copies(lander):
    env = make_env(LANDER, snapshot="fork")
    obs = env.reset(seed=1)[0]
    for _ in range(12):
        obs = env.step(lander.act(obs[None])[0].astype(np.float32))[0]
    deltas = np.random.default_rng(0).uniform(-0.5, 0.5, (1, 4, 6, 2))

    class Policy:  # one row at a time, as the server computes it
        spec = policy_spec(lander)

        def __call__(self, o):
            return np.concatenate([lander.act_and_params(x[None])[0] for x in o])

    served = closed_loop([env], [0], deltas, np.array([6]), Policy(), gamma=0.99, obs=obs[None])
    forked = _forks([exact_layer(env)], deltas, np.array([6]), Policy(), 0.99, obs[None])
    np.testing.assert_array_equal(served.returns, forked.returns)
    np.testing.assert_array_equal(served.final_obs, forked.final_obs)
    np.testing.assert_array_equal(served.steps, forked.steps)
    states, actions, terminated = nominal_rollouts([env], [0], [3], policy_spec(lander))[0]
    assert len(states) == 3 and not terminated
    np.testing.assert_array_equal(actions[0], lander.act(obs[None])[0])
    env.close()


def test_las_with_server_rollouts_equals_las_with_replay_snapshots(lander):
    """One episode (one row): the in-server look-ahead (env servers from the start) changes no number."""
    def run(snapshot):
        return evaluate(lander, LANDER, make_attack("las", budget=2.0, horizon=5, steps=5), episodes=1, seed=0,
                        max_steps=40, trace=True, snapshot=snapshot)

    served, replayed = run("fork"), run("replay")
    assert served.records[0]["return"] == replayed.records[0]["return"]
    assert [t["delta"] for t in served.traces] == [t["delta"] for t in replayed.traces]
    assert served.config["virtual_steps"] == replayed.config["virtual_steps"] > 0


def test_hybrid_envs_roll_out_in_the_server_only_once_old():
    env = make_env(LANDER)
    env.reset(seed=0)
    layer = exact_layer(env)
    assert not layer.rr_can_rollout()  # young: in-process replay forks are cheaper
    for _ in range(layer.switch_at):
        env.step(np.zeros(2, dtype=np.float32))
    assert layer.rr_can_rollout()
    env.close()
