"""Exact snapshots: bit-identical replays after restore, for all five paper envs (and Pendulum)."""

import gymnasium as gym
import numpy as np
import pytest

from robust_rl.envs import PAPER_ENVS, capture, check_env_id, fork, make_env, restore, snapshot_method
from robust_rl.envs.virtual import EnvListSims

ENVS = [*PAPER_ENVS, "Pendulum-v1"]


def _actions(env, n, seed):
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    return [rng.uniform(low, high).astype(env.action_space.dtype) for _ in range(n)]


def _rollout(env, actions):
    out = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append((np.array(obs, copy=True), r, term, trunc))
        if term or trunc:
            break
    return out


def _identical(a, b):
    assert len(a) == len(b)
    for (o1, r1, t1, u1), (o2, r2, t2, u2) in zip(a, b):
        assert np.array_equal(o1, o2) and o1.dtype == o2.dtype
        assert r1 == r2 and t1 == t2 and u1 == u2


@pytest.mark.parametrize("env_id", ENVS)
def test_restore_reproduces_bit_for_bit_after_divergence(env_id):
    env = make_env(env_id)
    try:
        env.reset(seed=7)
        _rollout(env, _actions(env, 25, seed=1))
        snap = capture(env)
        planned = _actions(env, 40, seed=2)
        reference = _rollout(env, planned)
        _rollout(env, _actions(env, 30, seed=3))  # diverge
        restore(env, snap)
        _identical(_rollout(env, planned), reference)
        restore(env, snap)  # a snapshot can be restored more than once
        _identical(_rollout(env, planned), reference)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["LunarLanderContinuous-v3", "Hopper-v5"])
def test_virtual_rollouts_leave_the_nominal_episode_unchanged(env_id):
    plain, probed = make_env(env_id), make_env(env_id)
    try:
        plain.reset(seed=11)
        probed.reset(seed=11)
        actions = _actions(plain, 60, seed=4)
        reference = _rollout(plain, actions)
        sims = EnvListSims([probed])
        got = []
        for k, a in enumerate(actions[: len(reference)]):
            sims.virtual_begin(np.array([0]))
            for va in _actions(probed, 5, seed=100 + k):
                sims.virtual_step(np.array([0]), va[None])
            sims.virtual_end(np.array([0]))
            obs, r, term, trunc, _ = probed.step(a)
            got.append((np.array(obs, copy=True), r, term, trunc))
        _identical(got, reference)
    finally:
        plain.close()
        probed.close()


@pytest.mark.parametrize("env_id", ["LunarLanderContinuous-v3", "Hopper-v5"])
def test_fork_is_an_exact_independent_copy(env_id):
    env = make_env(env_id)
    try:
        env.reset(seed=5)
        _rollout(env, _actions(env, 10, seed=0))
        copy = fork(env)
        planned = _actions(env, 20, seed=9)
        from_copy = _rollout(copy, planned)
        copy.close()
        _identical(_rollout(env, planned), from_copy)
    finally:
        env.close()


def test_time_limit_counter_is_part_of_the_snapshot():
    env = make_env("Pendulum-v1")  # TimeLimit of 200 steps
    try:
        env.reset(seed=0)
        actions = _actions(env, 200, seed=0)
        _rollout(env, actions[:195])
        snap = capture(env)
        tail = _rollout(env, actions[195:])
        assert tail[-1][3] and len(tail) == 5  # truncated exactly at step 200
        _rollout(env, actions[:3])  # (keeps going past the limit would be an error; reset instead)
        env.reset(seed=1)
        restore(env, snap)
        _identical(_rollout(env, actions[195:]), tail)
    finally:
        env.close()


def test_replay_snapshots_are_exact_too():
    env = make_env("LunarLanderContinuous-v3", snapshot="replay")
    try:
        assert snapshot_method(env) == "replay"
        env.reset(seed=3)
        _rollout(env, _actions(env, 30, seed=0))
        snap = capture(env)
        planned = _actions(env, 30, seed=1)
        reference = _rollout(env, planned)
        restore(env, snap)
        _identical(_rollout(env, planned), reference)
    finally:
        env.close()


def test_methods_per_family():
    for env_id, method in [("Hopper-v5", "mujoco"), ("BipedalWalker-v3", "fork"),
                           ("LunarLanderContinuous-v3", "hybrid"), ("Pendulum-v1", "fork")]:
        env = make_env(env_id)
        assert snapshot_method(env) == method
        env.close()


def test_env_without_exact_method_raises_clear_error():
    env = gym.make("Hopper-v5")
    with pytest.raises(ValueError, match="no exact snapshot method.*make_env"):
        capture(env)
    env.close()


def test_restore_into_another_env_id_raises():
    a, b = make_env("Hopper-v5"), make_env("Walker2d-v5")
    a.reset(seed=0)
    b.reset(seed=0)
    with pytest.raises(ValueError, match="cannot restore a snapshot"):
        restore(b, capture(a))
    a.close()
    b.close()


def test_unknown_env_id_names_close_matches():
    with pytest.raises(ValueError, match="unknown env id 'Hoper-v5'.*Hopper"):
        check_env_id("Hoper-v5")
    with pytest.raises(ValueError, match="unknown env id"):
        make_env("NoSuchEnv-v0")
    with pytest.raises(ValueError, match="unknown snapshot method"):
        make_env("Hopper-v5", snapshot="deepcopy")


def test_remote_env_reports_server_errors():
    from robust_rl.envs.remote import EnvServerError

    env = make_env("LunarLanderContinuous-v3", snapshot="fork")
    try:
        env.reset(seed=0)
        with pytest.raises(EnvServerError, match="no_such_method"):
            env.call("no_such_method")  # the server's error comes back, and the server lives on
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        assert obs.shape == (8,)
    finally:
        env.close()


def test_replay_is_refused_where_it_would_drift():
    """BipedalWalker keeps its Box2D world across resets: replayed states drift, so replay is an error."""
    for method in ("replay", "hybrid"):
        with pytest.raises(ValueError, match="not exact for 'BipedalWalker-v3'.*snapshot='fork'"):
            make_env("BipedalWalker-v3", snapshot=method)


@pytest.mark.parametrize("env_id", ["LunarLanderContinuous-v3"])
def test_hybrid_snapshots_are_exact_on_both_sides_of_the_switch(env_id):
    """Replay snapshots before ``switch_at``, forks after (the episode moves into a server), and back: every
    restore reproduces the fork-only env bit for bit, and the nominal episode never notices the move."""
    from robust_rl.envs.hybrid import HybridExactEnv

    env, ref = HybridExactEnv(env_id, {}, switch_at=10), make_env(env_id, snapshot="fork")
    try:
        env.reset(seed=21)
        ref.reset(seed=21)
        actions = _actions(ref, 60, seed=5)
        _identical(_rollout(env, actions[:5]), _rollout(ref, actions[:5]))
        young = capture(env)  # t = 5: a replay snapshot, the env stays in-process
        assert env.where == "local"
        _identical(_rollout(env, actions[5:15]), _rollout(ref, actions[5:15]))
        old = capture(env)  # t = 15: the episode moves into an env server
        assert env.where == "server" and env.elapsed_steps == 15
        ref_old = capture(ref)
        planned = _actions(ref, 30, seed=6)
        reference = _rollout(ref, planned)
        _identical(_rollout(env, planned), reference)
        _rollout(env, _actions(ref, 10, seed=7))  # diverge
        restore(env, old)
        _identical(_rollout(env, planned), reference)
        restore(env, young)  # back in-process
        assert env.where == "local"
        restore(ref, ref_old)
        fresh = make_env(env_id, snapshot="fork")
        fresh.reset(seed=21)
        _rollout(fresh, actions[:5])
        _identical(_rollout(env, actions[5:25]), _rollout(fresh, actions[5:25]))
        fresh.close()
    finally:
        env.close()
        ref.close()


def test_hybrid_seedless_reset_after_the_move_continues_the_random_stream():
    from robust_rl.envs.hybrid import HybridExactEnv

    env, ref = HybridExactEnv("LunarLanderContinuous-v3", {}, switch_at=4), make_env(
        "LunarLanderContinuous-v3", snapshot="fork")
    try:
        env.reset(seed=2)
        ref.reset(seed=2)
        actions = _actions(ref, 80, seed=8)
        _identical(_rollout(env, actions[:10]), _rollout(ref, actions[:10]))
        fork(env).close()  # t = 10 >= 4: moved into a server
        assert env.where == "server"
        _identical(_rollout(env, actions[10:]), _rollout(ref, actions[10:]))
        o1, _ = env.reset()  # no seed: the next episode draws from the env's RNG where the server left it
        o2, _ = ref.reset()
        assert env.where == "local" and np.array_equal(o1, o2)
        _identical(_rollout(env, actions[:30]), _rollout(ref, actions[:30]))
    finally:
        env.close()
        ref.close()


def test_las_gives_identical_results_with_every_snapshot_method(monkeypatch):
    """Exact is exact: the same LAS evaluation through replay, forks and the hybrid (switching mid-episode)."""
    import robust_rl.envs.hybrid as hybrid
    from robust_rl.agents import load_agent
    from robust_rl.attacks import LAS
    from robust_rl.eval import evaluate

    monkeypatch.setattr(hybrid, "HYBRID_SWITCH_AT", 12)
    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    runs = {}
    for method in ("fork", "replay", "hybrid"):
        res = evaluate(victim, "LunarLanderContinuous-v3", LAS(budget=4, horizon=5, steps=5), episodes=2, seed=3,
                       max_steps=40, snapshot=method)
        runs[method] = [(r["return"], r["length"], r["spent_l2"]) for r in res.to_records()]
    assert runs["fork"] == runs["replay"] == runs["hybrid"]


def _mujoco_registry():
    """Every env id gymnasium registers with a MuJoCo entry point (v4 and v5 today)."""
    return sorted(k for k, s in gym.registry.items()
                  if isinstance(s.entry_point, str) and s.entry_point.startswith("gymnasium.envs.mujoco"))


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("env_id", _mujoco_registry())
def test_every_registered_mujoco_env_replays_bit_for_bit_or_is_refused(env_id):
    """Restore after divergence, restore into a never-reset env, and fork + unseeded reset (the RNG), each
    bit for bit. Envs gymnasium cannot build here (Pusher-v4 needs mujoco<3) are refused, named."""
    try:
        gym.make(env_id).close()
    except ImportError:
        with pytest.raises(ValueError, match=f"'{env_id}' cannot be built"):
            make_env(env_id)
        return
    env = make_env(env_id)
    try:
        assert snapshot_method(env) == "mujoco"
        env.reset(seed=7)
        _rollout(env, _actions(env, 4, seed=1))
        snap = capture(env)
        planned = _actions(env, 6, seed=2)
        reference = _rollout(env, planned)
        _rollout(env, _actions(env, 4, seed=3))  # diverge
        restore(env, snap)
        _identical(_rollout(env, planned), reference)
        fresh = make_env(env_id)  # never reset: the restore alone makes it steppable
        restore(fresh, snap)
        _identical(_rollout(fresh, planned), reference)
        fresh.close()
        copy = fork(env)  # the fork carries the RNG: an unseeded reset draws the same initial state
        o1, _ = copy.reset()
        o2, _ = env.reset()
        assert np.array_equal(o1, o2)
        _identical(_rollout(copy, planned), _rollout(env, planned))
        copy.close()
    finally:
        env.close()


def test_mujoco_snapshots_are_values():
    """A snapshot keeps its state while the env moves on and other snapshots are taken (pooled buffers)."""
    import copy as copymod

    env = make_env("Ant-v5", seed=0)
    try:
        first = capture(env)
        t0 = first.time
        assert copymod.copy(first) is first and copymod.deepcopy(first) is first
        planned = _actions(env, 5, seed=0)
        reference = _rollout(env, planned)
        others = [capture(env) for _ in range(3)]  # later states, then their buffers go back to the pool
        del others
        _rollout(env, _actions(env, 3, seed=1))
        capture(env)
        assert first.time == t0 and first.elapsed_steps == 0
        restore(env, first)
        _identical(_rollout(env, planned), reference)
        import pickle

        restore(env, pickle.loads(pickle.dumps(first)))  # a pickled snapshot carries its own mjData
        _identical(_rollout(env, planned), reference)
    finally:
        env.close()


def test_restore_into_an_env_of_another_layout_raises():
    from robust_rl.envs.mujoco_state import MujocoExactEnv

    walker = make_env("Walker2d-v5", seed=0)
    mislabeled = MujocoExactEnv(gym.make("Hopper-v5"), "Walker2d-v5", {})  # same id, another model
    mislabeled.reset(seed=0)
    try:
        with pytest.raises(ValueError, match="does not fit this env's MuJoCo model"):
            restore(mislabeled, capture(walker))
    finally:
        walker.close()
        mislabeled.close()


@pytest.mark.parametrize("env_id,method", [("LunarLanderContinuous-v3", "auto"), ("Pendulum-v1", "replay"),
                                           ("Pendulum-v1", "fork")])
def test_restore_into_a_never_reset_env_is_steppable_for_every_method(env_id, method):
    env, fresh = make_env(env_id, seed=4, snapshot=method), make_env(env_id, snapshot=method)
    try:
        _rollout(env, _actions(env, 6, seed=0))
        snap = capture(env)
        planned = _actions(env, 8, seed=1)
        reference = _rollout(env, planned)
        restore(fresh, snap)
        _identical(_rollout(fresh, planned), reference)
    finally:
        env.close()
        fresh.close()
