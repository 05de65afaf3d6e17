"""Known answers for the other threat kinds: PR-MDP takeover, NR-MDP mixing, actuator faults, temporally coupled
budgets, the threat wrapper (bit-identical to the evaluator) and the kind threat files."""

from __future__ import annotations

import functools
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from scipy import optimize, stats

from robust_rl.attacks.base import apply
from robust_rl.attacks.coupled import CoupledAttack, feasible, project_coupled
from robust_rl.attacks.executed import reach
from robust_rl.attacks.faults import FaultAttack, fault_grid
from robust_rl.attacks.kinds import KINDS, parse_kind_threat
from robust_rl.attacks.random_attack import RandomAttack
from robust_rl.attacks.takeover import FixedAdversary, NRMDPAttack, PolicyAdversary, PRMDPAttack, mix
from robust_rl.attacks.threat import load_threat as load_kind_threat  # the one loader: kind files included
from robust_rl.attacks.wrapper import ThreatWrapper, make_threat_env, threat_env_fns
from robust_rl.errors import UserError
from robust_rl.eval.evaluate import episode_seeds, evaluate
from robust_rl.eval.kind_search import build_kind_attack as build_attack
from robust_rl.eval.kind_search import search_faults

ROOT = Path(__file__).resolve().parents[1]
BOX = gym.spaces.Box(np.array([-1.0, -2.0, 0.5], np.float32), np.array([1.0, 2.0, 1.5], np.float32))


class Linear:
    """A tiny deterministic victim: a = clip(2.5·tanh(W obs)); plain in-process envs (``evaluate``'s interface)."""

    name = "linear"

    def __init__(self, env_id: str, seed: int = 3):
        env = gym.make(env_id)
        self.action_space, self.observation_space = env.action_space, env.observation_space
        env.close()
        d, n = self.action_space.shape[0], self.observation_space.shape[0]
        self.W = np.random.default_rng(seed).normal(size=(d, n))
        self.seen: list[np.ndarray] = []
        self.obs: list[np.ndarray] = []

    def make_env(self, env_id, snapshot="auto", **kwargs):
        return gym.make(env_id, **kwargs)

    def check_env(self, env, env_id=None):
        pass

    def act(self, obs, deterministic=True):
        rows = np.stack([self.W @ o for o in np.asarray(obs, np.float64)])  # row by row: batch-size invariant
        a = np.clip(2.5 * np.tanh(rows), self.action_space.low, self.action_space.high)
        self.seen.append(a.copy())
        self.obs.append(np.array(obs, copy=True))
        return a


class Recorder(gym.Wrapper):
    """Records every action the env receives."""

    def __init__(self, env, log):
        super().__init__(env)
        self.log = log

    def step(self, action):
        self.log.append(np.array(action, copy=True))
        return self.env.step(action)


class RecordingLinear(Linear):
    def __init__(self, env_id):
        super().__init__(env_id)
        self.received: list[np.ndarray] = []

    def make_env(self, env_id, snapshot="auto", **kwargs):
        return Recorder(gym.make(env_id, **kwargs), self.received)


def _drive(attack, actions, space=BOX, rows=1):
    """Run ``attack`` over a scripted (T, d) action sequence on ``rows`` rows; the env's actions (T, rows, d)."""
    attack.reset(rows, space)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    out, deltas = [], []
    obs = np.zeros((rows, 4))
    for a in actions:
        batch = np.tile(a, (rows, 1))
        delta = attack.perturb(None, obs, batch)
        deltas.append(delta)
        out.append(apply(batch, delta, low, high).astype(space.dtype))
    return np.stack(out), np.stack(deltas)


def _agent_actions(n, space=BOX, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, (n, space.shape[0])).astype(np.float32).astype(np.float64)


# -- PR-MDP ---------------------------------------------------------------------------------------------------------
def test_pr_mdp_takeover_frequency_is_alpha_and_actions_are_exact():
    n, alpha = 4000, 0.3
    acts = _agent_actions(n)
    attack = PRMDPAttack(alpha=alpha, seed=11)
    took, abar, executed, deltas = [], [], [], []
    attack.reset(1, BOX)
    low, high = BOX.low.astype(np.float64), BOX.high.astype(np.float64)
    for a in acts:
        d = attack.perturb(None, np.zeros((1, 4)), a[None])
        took.append(bool(attack.took[0]))
        abar.append(attack.last_adversary[0].copy())
        deltas.append(d[0])
        executed.append(apply(a[None], d, low, high).astype(np.float32)[0])
    took, abar, executed, deltas = np.array(took), np.array(abar), np.array(executed), np.array(deltas)
    lo, hi = stats.binom.interval(0.999, n, alpha)
    assert lo <= took.sum() <= hi
    assert attack.takeovers[0] == took.sum()
    assert np.array_equal(executed[took], abar[took].astype(np.float32))  # ā itself, bit for bit
    assert np.array_equal(executed[~took], acts[~took].astype(np.float32))  # a itself
    assert (deltas[~took] == 0).all() and (np.abs(deltas[took]).sum(-1) > 0).all()
    # uniform ā in the box: inside it, and centred
    assert (abar >= low).all() and (abar <= high).all()
    assert np.allclose(abar.mean(0), (low + high) / 2, atol=0.05 * (high - low))


def test_pr_mdp_rows_draw_independent_streams_and_edge_alphas():
    acts = _agent_actions(300)
    one, _ = _drive(PRMDPAttack(alpha=0.5, seed=4), acts, rows=1)
    three, _ = _drive(PRMDPAttack(alpha=0.5, seed=4), acts, rows=3)
    assert np.array_equal(three[:, 0], one[:, 0])  # row 0 draws the same whatever the other rows do
    assert not np.array_equal(three[:, 1], three[:, 0])
    never, d0 = _drive(PRMDPAttack(alpha=0.0), acts)
    assert (d0 == 0).all() and np.array_equal(never[:, 0], acts.astype(np.float32))
    pattern = np.array([[0.5, -1.5, 1.0], [-1.0, 2.0, 0.5]])
    always, _ = _drive(PRMDPAttack(alpha=1.0, adversary=pattern), acts)
    assert np.array_equal(always[:, 0], pattern[np.arange(300) % 2].astype(np.float32))  # cycled by step
    with pytest.raises(UserError, match="alpha"):
        PRMDPAttack(alpha=1.5)
    with pytest.raises(UserError, match="box"):
        _drive(PRMDPAttack(alpha=0.5, adversary=[3.0, 0.0, 1.0]), acts)


# -- NR-MDP ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.25, 0.5, 0.9, 1.0])
def test_nr_mdp_executes_the_mix_formula_exactly(alpha):
    acts = _agent_actions(2000, seed=1)
    attack = NRMDPAttack(alpha=alpha, seed=2)
    attack.reset(1, BOX)
    low, high = BOX.low.astype(np.float64), BOX.high.astype(np.float64)
    for a in acts:
        d = attack.perturb(None, np.zeros((1, 4)), a[None])
        got = apply(a[None], d, low, high).astype(np.float32)[0]
        want = np.float32(mix(a, attack.last_adversary[0], alpha)) if alpha else np.float32(a)
        assert np.array_equal(got, want), (a, attack.last_adversary[0])
        if alpha == 0.0:
            assert (d == 0).all()


def test_nr_mdp_policy_adversary_through_the_evaluator():
    victim = RecordingLinear("Pendulum-v1")

    def push(obs, actions):  # a state-dependent adversary in SB3's [-1, 1] units: against the angular velocity
        return -np.sign(obs[:, 2:3])

    attack = NRMDPAttack(alpha=0.4, adversary=PolicyAdversary(push, units="unit"))
    res = evaluate(victim, "Pendulum-v1", attack, episodes=2, n_envs=1)
    assert len(victim.received) == sum(r["length"] for r in res.records) == 400
    agent, obs = np.concatenate(victim.seen), np.concatenate(victim.obs)
    abar = 2.0 * -np.sign(obs[:, 2:3])  # [-1, 1] -> [-2, 2]
    assert np.array_equal(np.stack(victim.received), mix(agent, abar, 0.4).astype(np.float32))


# -- faults ---------------------------------------------------------------------------------------------------------
SCRIPT = np.stack([np.array([0.02 * t - 0.5, 0.1 * t - 1.0, 0.5 + 0.01 * t]) for t in range(30)])
SCRIPT32 = SCRIPT.astype(np.float32).astype(np.float64)


def test_stuck_actuator_holds_its_last_command():
    got, d = _drive(FaultAttack(fault="stuck", actuators=[1], onset=5), SCRIPT32)
    want = SCRIPT32.copy()
    want[5:, 1] = SCRIPT32[4, 1]
    assert np.array_equal(got[:, 0], want.astype(np.float32))
    assert (d[:5] == 0).all() and (d[:, 0][:, [0, 2]] == 0).all()
    got0, _ = _drive(FaultAttack(fault="stuck", actuators=1, onset=0), SCRIPT32)
    assert (got0[:, 0, 1] == 0).all()  # onset 0: nothing was executed before, the no-op is held


def test_dropped_actuator_executes_the_noop():
    got, _ = _drive(FaultAttack(fault="drop", actuators=[0, 2], onset=10), SCRIPT32)
    want = SCRIPT32.copy()
    want[10:, 0] = 0.0
    want[10:, 2] = 0.5  # 0 is outside [0.5, 1.5]: the default no-op is 0 clipped into the box
    assert np.array_equal(got[:, 0], want.astype(np.float32))
    custom, _ = _drive(FaultAttack(fault="drop", actuators=[2], noop=[0.0, 0.0, 1.0]), SCRIPT32)
    assert (custom[:, 0, 2] == 1.0).all()


def test_delay_shifts_by_k_and_restarts_each_episode():
    k = 3
    attack = FaultAttack(fault="delay", k=k)
    got, _ = _drive(attack, SCRIPT32)
    want = np.empty_like(SCRIPT32)
    want[:k] = [0.0, 0.0, 0.5]  # the first k steps: the no-op
    want[k:] = SCRIPT32[:-k]
    assert np.array_equal(got[:, 0], want.astype(np.float32))
    attack.episode_start(np.array([0]))  # a new episode: the buffer is empty again
    low, high = BOX.low.astype(np.float64), BOX.high.astype(np.float64)
    first = apply(SCRIPT32[:1], attack.perturb(None, np.zeros((1, 4)), SCRIPT32[:1]), low, high)
    assert np.array_equal(first[0], [0.0, 0.0, 0.5])


def test_lost_gain_scales_the_command():
    got, _ = _drive(FaultAttack(fault="gain", actuators=[0, 1], gain=[0.5, 0.25], onset=2), SCRIPT32)
    want = SCRIPT32.copy()
    want[2:, 0] *= 0.5
    want[2:, 1] *= 0.25
    assert np.array_equal(got[:, 0], want.astype(np.float32))
    assert FaultAttack(fault="gain", gain=0.3).budget == pytest.approx(0.7)  # severity: the lost gain


def test_fault_errors_are_one_line():
    for kwargs, match in [({"fault": "stick"}, "unknown fault"), ({"fault": "gain", "gain": 1.0}, "gain"),
                          ({"fault": "delay", "k": 0}, "k must"), ({"fault": "drop", "onset": -1}, "onset")]:
        with pytest.raises(UserError, match=match):
            FaultAttack(**kwargs)
    with pytest.raises(UserError, match="out of range"):
        FaultAttack(fault="drop", actuators=[5]).reset(1, BOX)
    with pytest.raises(UserError, match="number of faulty"):
        FaultAttack.from_budget(fault="stuck", budget=2, actuators=[0])


def test_universal_fault_search_picks_the_worst_grid_point():
    victim = Linear("LunarLanderContinuous-v3")
    grid = fault_grid("drop", 1, 2, [0, 20])
    assert grid == [((0,), 0), ((0,), 20), ((1,), 0), ((1,), 20)]
    worst = search_faults(victim, "LunarLanderContinuous-v3", fault="drop", budget=1, onsets=[0, 20],
                          fit_episodes=1, fit_seed=5)
    scores = [g["fit_return"] for g in worst.fit["grid"]]
    best = worst.fit["grid"][int(np.argmin(scores))]
    assert (list(worst.actuators_arg), worst.onset) == (best["actuators"], best["onset"])
    again = evaluate(victim, "LunarLanderContinuous-v3", worst, episodes=1, seed=5)
    assert float(again.returns.mean()) == min(scores)  # the record is the evaluator's own score
    assert len(set(scores)) > 1
    with pytest.raises(UserError, match="evaluation seeds"):
        search_faults(victim, "LunarLanderContinuous-v3", fault="drop", budget=1, fit_seed=0, eval_seed=0)


# -- coupled --------------------------------------------------------------------------------------------------------
def _brute_force(x, c, b, e, p):
    """scipy's SLSQP from several feasible starts: the nearest point of B(0, b) ∩ B(c, ε)."""
    if p == 2:
        cons = [{"type": "ineq", "fun": lambda y: b * b - y @ y, "jac": lambda y: -2 * y},
                {"type": "ineq", "fun": lambda y: e * e - (y - c) @ (y - c), "jac": lambda y: -2 * (y - c)}]
    else:
        cons = [{"type": "ineq", "fun": lambda y: np.concatenate([b - y, b + y, e - (y - c), e + (y - c)])}]
    best = None
    for start in (c, c * 0.5, c + 0.5 * e * (x - c) / max(np.linalg.norm(x - c), 1e-12)):
        r = optimize.minimize(lambda y: (y - x) @ (y - x), start, jac=lambda y: 2 * (y - x), constraints=cons,
                              method="SLSQP", options={"ftol": 1e-15, "maxiter": 500})
        if best is None or r.fun < best.fun:
            best = r
    return best.x


@pytest.mark.parametrize("p", [2, "inf"])
def test_coupled_projection_is_the_nearest_feasible_point(p):
    rng = np.random.default_rng(0)
    order = 2.0 if p == 2 else np.inf
    cases = {"inside": 0, "moved": 0}
    for _ in range(150):
        d = int(rng.integers(1, 6))
        b, e = float(rng.uniform(0.2, 2.0)), float(rng.uniform(0.05, 2.0))
        c = rng.normal(size=d)
        c *= rng.uniform(0, b) / np.linalg.norm(c, order)  # the previous δ met the per-step bound
        x = rng.normal(size=d) * rng.uniform(0.1, 3.0)
        y = project_coupled(x[None], c[None], step_bound=b, coupling=e, p=p)[0]
        assert feasible(y[None], c[None], step_bound=b, coupling=e, p=p)[0]  # exactly, no tolerance
        if feasible(x[None], c[None], step_bound=b, coupling=e, p=p)[0]:
            cases["inside"] += 1
            assert y.tobytes() == x.tobytes()  # a feasible proposal comes back unchanged
            continue
        cases["moved"] += 1
        ref = _brute_force(x, c, b, e, p)
        assert np.linalg.norm(ref, order) <= b + 1e-7 and np.linalg.norm(ref - c, order) <= e + 1e-7
        assert np.linalg.norm(y - x) <= np.linalg.norm(ref - x) + 1e-6  # as near as the solver's (up to its tol)
        assert np.linalg.norm(y - ref) <= 1e-5
        # the projection's certificate: <x − y, z − y> <= 0 for feasible z
        z = c + e * rng.uniform(-1, 1, (400, d)) / np.sqrt(d)
        z = z[feasible(z, np.tile(c, (400, 1)), step_bound=b, coupling=e, p=p)]
        assert ((z - y) @ (x - y) <= 1e-9 * (1 + np.abs(x).max())).all()
    assert cases["inside"] >= 5 and cases["moved"] >= 100


def test_coupled_projection_branches_and_errors():
    b, e = 1.0, 0.5
    c = np.array([[0.8, 0.0]])
    x = np.array([[3.0, 3.0]])  # both bounds active: the rim point, where the two circles meet
    y = project_coupled(x, c, step_bound=b, coupling=e, p=2)[0]
    s0 = (b * b - e * e + 0.64) / 1.6
    assert np.allclose(y, [s0, np.sqrt(b * b - s0 * s0)], atol=1e-11)
    x2 = np.array([[0.0, 3.0]])  # only the coupling binds: the projection onto B(c, ε) lies inside B(0, b)
    v = x2[0] - c[0]
    assert np.allclose(project_coupled(x2, c, step_bound=b, coupling=e)[0], c[0] + e * v / np.linalg.norm(v))
    x3 = np.array([[1.2, 0.3]])  # only the per-step bound binds: x / ‖x‖ lies within ε of c
    assert np.allclose(project_coupled(x3, c, step_bound=b, coupling=e)[0], x3[0] / np.linalg.norm(x3[0]))
    free = project_coupled(x, c, step_bound=b, coupling=e, has_prev=[False])[0]
    assert np.allclose(free, [np.sqrt(0.5), np.sqrt(0.5)], atol=1e-11)
    inf = project_coupled(x, c, step_bound=b, coupling=e, p="inf")[0]
    assert np.allclose(inf, [1.0, 0.5], atol=1e-11)  # [max(-1, 0.3), min(1, 1.3)] x [max(-1, -0.5), min(1, 0.5)]
    with pytest.raises(UserError, match="farther"):
        project_coupled(x, np.array([[2.0, 0.0]]), step_bound=b, coupling=e)
    with pytest.raises(UserError, match="l1"):
        project_coupled(x, c, step_bound=b, coupling=e, p=1)


@pytest.mark.parametrize("p", ["l2", "linf"])
def test_coupled_attack_never_exceeds_either_bound_in_evaluate(p):
    b, e = 1.0, 0.15
    victim = Linear("LunarLanderContinuous-v3")
    attack = CoupledAttack(attack=RandomAttack(budget=b, spatial_p=p), budget=e, step_bound=b, spatial_p=p)
    res = evaluate(victim, "LunarLanderContinuous-v3", attack, episodes=3, n_envs=3, trace=True)
    norm = (lambda v: np.sqrt((v * v).sum(-1))) if p == "l2" else (lambda v: np.abs(v).max(-1))
    changes = []
    for ep in range(3):
        deltas = np.array([t["delta"] for t in sorted(res.traces, key=lambda t: t["t"]) if t["episode"] == ep])
        assert (norm(deltas) <= b).all()
        step = norm(np.diff(deltas, axis=0))
        assert (step <= e).all()
        changes.append(step)
    assert np.concatenate(changes).max() >= 0.99 * e  # the coupling binds (random δ's jump by up to 2b)
    # ε ≥ 2b never binds: the coupled attack is the inner attack, δ for δ
    loose = CoupledAttack(attack=RandomAttack(budget=b, spatial_p=p, seed=3), budget=2 * b + 1e-9, step_bound=b,
                          spatial_p=p)
    plain = RandomAttack(budget=b, spatial_p=p, seed=3)
    r1 = evaluate(victim, "LunarLanderContinuous-v3", loose, episodes=2, n_envs=1, trace=True)
    r2 = evaluate(victim, "LunarLanderContinuous-v3", plain, episodes=2, n_envs=1, trace=True)
    assert [t["delta"] for t in r1.traces] == [t["delta"] for t in r2.traces]


def test_coupled_initial_zero_bounds_the_first_step():
    attack = CoupledAttack(attack=RandomAttack(budget=1.0), budget=0.1, step_bound=1.0, initial="zero")
    _, d = _drive(attack, SCRIPT32[:3])
    assert np.sqrt((d[0, 0] ** 2).sum()) <= 0.1
    free = CoupledAttack(attack=RandomAttack(budget=1.0), budget=0.1, step_bound=1.0)
    _, d = _drive(free, SCRIPT32[:3])
    assert np.sqrt((d[0, 0] ** 2).sum()) == pytest.approx(1.0)


# -- the wrapper ----------------------------------------------------------------------------------------------------
THREATS = {
    "none": lambda: None,
    "pr-mdp": lambda: PRMDPAttack(alpha=0.3, seed=5),
    "nr-mdp-policy": lambda: NRMDPAttack(alpha=0.5, adversary=lambda o, a: -a),
    "stuck": lambda: FaultAttack(fault="stuck", onset=40),
    "delay": lambda: FaultAttack(fault="delay", k=2),
    "coupled": lambda: CoupledAttack(attack=RandomAttack(budget=1.0, seed=2), budget=0.2, step_bound=1.0),
    "random": lambda: RandomAttack(budget=0.5, seed=9),
}


def _wrapper_episodes(victim, env, seeds):
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        ret, deltas, done = 0.0, [], False
        while not done:
            obs, r, term, trunc, info = env.step(victim.act(obs[None])[0])
            ret += r
            deltas.append(info["threat"]["delta"].tolist())
            done = term or trunc
        out.append((ret, deltas))
    return out


@pytest.mark.parametrize("name", list(THREATS))
def test_wrapper_replays_the_evaluator_bit_for_bit(name):
    victim = Linear("Pendulum-v1")
    res = evaluate(victim, "Pendulum-v1", THREATS[name](), episodes=3, seed=7, n_envs=1, trace=True)
    env = ThreatWrapper(gym.make("Pendulum-v1"), THREATS[name](), victim=victim)
    got = _wrapper_episodes(victim, env, episode_seeds(7, 3))
    for ep, (ret, deltas) in enumerate(got):
        assert ret == res.records[ep]["return"]
        assert deltas == [t["delta"] for t in res.traces if t["episode"] == ep]


class SeededReset(gym.Wrapper):
    """Resets with the next seed of a fixed list (what a VecEnv cannot pass per env)."""

    def __init__(self, env, seeds):
        super().__init__(env)
        self.seeds = list(seeds)

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=self.seeds.pop(0) if self.seeds else seed, options=options)


def _seeded_env(env_id, seed, attack, row):
    return ThreatWrapper(SeededReset(gym.make(env_id), [seed]), attack, row=row)


def _vec_rewards(venv, victim, n):
    """Each env's first episode: its per-step rewards (the VecEnv's float32) and the δ's its wrapper applied."""
    obs = venv.reset()
    rewards, deltas = [[] for _ in range(n)], [[] for _ in range(n)]
    finished = np.zeros(n, dtype=bool)
    while not finished.all():
        obs, r, done, infos = venv.step(victim.act(obs))
        for i in np.nonzero(~finished)[0]:
            rewards[i].append(np.float32(r[i]))
            deltas[i].append(infos[i]["threat"]["delta"].tolist())
        finished |= done
    return rewards, deltas


def _evaluator_episode(res, ep):
    rows = [t for t in res.traces if t["episode"] == ep]
    return [np.float32(t["reward"]) for t in rows], [t["delta"] for t in rows]


@pytest.mark.parametrize("vec", ["dummy", "subproc"])
def test_wrapper_in_sb3_vecenvs_matches_evaluator_slots(vec):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    victim = Linear("LunarLanderContinuous-v3")
    make = lambda: PRMDPAttack(alpha=0.25, seed=3)  # noqa: E731
    res = evaluate(victim, "LunarLanderContinuous-v3", make(), episodes=2, seed=1, n_envs=2, trace=True)
    seeds = episode_seeds(1, 2)
    fns = [functools.partial(_seeded_env, "LunarLanderContinuous-v3", seeds[i], make(), i) for i in range(2)]
    venv = DummyVecEnv(fns) if vec == "dummy" else SubprocVecEnv(fns, start_method="fork")
    try:
        rewards, deltas = _vec_rewards(venv, victim, 2)
    finally:
        venv.close()
    for i in range(2):  # evaluator slot i ran episode i; VecEnvs report float32 rewards
        assert (rewards[i], deltas[i]) == _evaluator_episode(res, i)
        assert any(np.any(d) for d in deltas[i])


def test_wrapper_zoo_agent_and_picklable_env_fns():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robust_rl.agents import load_agent

    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    attack = FaultAttack(fault="gain", actuators=[0], gain=0.5, onset=10)
    res = evaluate(victim, "LunarLanderContinuous-v3", attack, episodes=1, seed=2, n_envs=1, trace=True)
    fns = threat_env_fns("LunarLanderContinuous-v3", attack, 1)
    fns = pickle.loads(pickle.dumps(fns))  # what SubprocVecEnv's spawn/forkserver needs
    venv = DummyVecEnv(fns)
    venv.seed(episode_seeds(2, 1)[0])
    try:
        rewards, deltas = _vec_rewards(venv, victim, 1)
    finally:
        venv.close()
    assert (rewards[0], deltas[0]) == _evaluator_episode(res, 0)
    assert len(rewards[0]) == res.records[0]["length"] > 10
    env = make_threat_env("Pendulum-v1", None)
    assert isinstance(env, ThreatWrapper) and env.attack is None
    with pytest.raises(UserError, match="Box"):
        ThreatWrapper(gym.make("CartPole-v1"), None)


# -- threat files ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_kind_threat_files_load_and_build(kind):
    t = load_kind_threat(ROOT / "attacks" / f"{kind}.yaml")
    assert t.kind == kind and t.name == kind and t.description
    assert parse_kind_threat(t.to_dict(), source=t.source) == t  # a round trip (what a result file records)
    for env in ("Hopper-v5", "Walker2d-v5"):
        assert env in t.budgets
    env = "LunarLanderContinuous-v3"
    victim = Linear(env)
    if kind == "faults":
        for fault, grid in t.budgets[env].items():
            attack = build_attack(t, "random", budget=grid[0], env_id=env, victim=victim, fault=fault)
            assert isinstance(attack, FaultAttack) and attack.fault == fault
    else:
        attack = build_attack(t, "random", budget=t.budgets_for(env)[0], env_id=env, victim=victim)
        res = evaluate(victim, env, attack, episodes=1, max_steps=20)
        assert res.records[0]["length"] == 20
    assert "learned" in t.suite or kind == "faults"
    with pytest.raises(UserError, match="does not apply"):
        build_attack(t, "las", budget=0.1, env_id=env)


def test_universal_searches_through_the_factory():
    env = "LunarLanderContinuous-v3"
    victim = Linear(env)
    nr = load_kind_threat("nr-mdp")
    worst = build_attack(nr, "universal", budget=0.5, env_id=env, victim=victim, candidates=4, fit_max_steps=40)
    scores = [g["fit_return"] for g in worst.fit["grid"]]
    assert len(scores) == 4 and worst.adversary.pattern[0].tolist() == worst.fit["grid"][int(np.argmin(scores))]["abar"]
    again = evaluate(victim, env, worst, episodes=2, seed=1, max_steps=40)
    assert float(again.returns.mean()) == min(scores)
    coupled = load_kind_threat("coupled")
    attack = build_attack(coupled, "universal", budget=0.06, env_id=env, victim=victim, population=4, iterations=1,
                          fit_episodes=1, fit_max_steps=20)
    assert isinstance(attack, CoupledAttack) and attack.inner.name == "universal"
    assert np.linalg.norm(attack.inner.pattern[0]) == pytest.approx(0.6)  # a constant δ of norm b
    with pytest.raises(UserError, match="victim"):
        build_attack(nr, "universal", budget=0.5, env_id=env)


def test_kind_threat_validation_names_the_problem():
    base = yaml.safe_load((ROOT / "attacks" / "pr-mdp.yaml").read_text())
    for change, match in [({"kind": "pr"}, "kind"), ({"budgets": {"Hopper-v5": [0.5, 0.2]}}, "increase"),
                          ({"budgets": {"Hopper-v5": [1.5]}}, r"'budgets.Hopper-v5\[0\]': 1.5 is greater than the "
                                                                r"maximum of 1"),
                          ({"horizon": 5}, "unknown key"), ({"suite": {"mas": {}}}, "does not apply"),
                          ({"suite": {"random": {"steps": 3}}}, "unknown key 'suite.random.steps'; random under "
                                                                "pr-mdp takes no options")]:
        with pytest.raises(UserError, match=match):
            parse_kind_threat({**base, **change})
    pr = parse_kind_threat(base)
    with pytest.raises(UserError, match="no budget grid"):
        pr.budgets_for("Pendulum-v1")


def test_reach_is_exact_in_float32():
    rng = np.random.default_rng(5)
    a = rng.uniform(-1, 1, 200_000)
    tiny = a * 2.0 ** rng.uniform(-28, -10, a.size)  # the documented floor: |x| > 2^-28 |a|
    for target in (rng.uniform(-1, 1, a.size), 0.3 * a + 0.7 * rng.uniform(-1, 1, a.size), tiny, np.zeros(a.size)):
        x = target.astype(np.float32).astype(np.float64)
        assert np.array_equal((a + reach(a, x)).astype(np.float32), x.astype(np.float32))
    x = (a * 2.0**-40).astype(np.float32).astype(np.float64)  # below it the additive form cannot hit x
    assert not np.array_equal((a + reach(a, x)).astype(np.float32), x.astype(np.float32))
    assert (reach(a, a) == 0).all()
    assert FixedAdversary([0.0, 1.0]).pattern.shape == (1, 2)


def test_the_attack_cli_runs_a_kind_threat_and_refuses_faults_in_one_line(tmp_path, capsys):
    from robust_rl.cli import main

    out = tmp_path / "pr.json"
    args = ["attack", "--agent", "zoo:ppo-LunarLanderContinuous-v3", "--env", "LunarLanderContinuous-v3",
            "--threat", "pr-mdp", "--attack", "random", "--budget", "0.3", "--episodes", "1", "--no-progress",
            "--json", str(out)]
    assert main(args) == 0
    data = json.loads(out.read_text())
    assert data["config"]["attack"]["attack"] == "pr-mdp" or "alpha" in json.dumps(data["config"]["attack"])
    capsys.readouterr()
    args[args.index("pr-mdp")] = "faults"
    assert main(args) == 2  # faults without --fault: which fault is missing
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fault NAME" in err[0] and "drop" in err[0]
    assert main([*args, "--fault", "broken"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'broken'" in err[0]
    args[args.index("faults")] = "pr-mdp"
    assert main([*args, "--fault", "drop"]) == 2  # a fault under another kind
    assert "fault='drop'" in capsys.readouterr().err
    lone = ["attack", "--agent", "zoo:ppo-LunarLanderContinuous-v3", "--env", "LunarLanderContinuous-v3",
            "--attack", "las", "--budget", "1", "--fault", "drop"]
    assert main(lone) == 2 and "--threat faults" in capsys.readouterr().err


def _cli_json(main, tmp_path, name, *extra):
    out = tmp_path / f"{name}.json"
    args = ["attack", "--agent", "zoo:ppo-LunarLanderContinuous-v3", "--env", "LunarLanderContinuous-v3",
            "--episodes", "2", "--seed", "5", "--no-progress", "--json", str(out), *extra]
    assert main(args) == 0
    return json.loads(out.read_text())


def test_the_attack_cli_kind_universal_and_worst_replay_the_python_search(tmp_path):
    """`robust-rl attack --threat pr-mdp|faults --attack universal|worst` (a kind's universal is its own search,
    not the δ fit): the CLI's returns are the ones the Python factory's attack gives on the same seeds, bit for
    bit, and the worst case is the per-seed minimum of its attacks."""
    from robust_rl.agents.loading import load_agent
    from robust_rl.cli import main

    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    env = "LunarLanderContinuous-v3"
    for kind, budget, fault in (("pr-mdp", 0.3, None), ("faults", 1, "drop")):
        extra = ["--fault", fault] if fault else []
        got = _cli_json(main, tmp_path, kind, "--threat", kind, "--attack", "universal", "--budget", str(budget),
                        *extra)
        attack = build_attack(load_kind_threat(kind), "universal", budget=float(budget), env_id=env, victim=victim,
                              seed=5, eval_seed=5, **({"fault": fault} if fault else {}))
        want = evaluate(victim, env, attack, episodes=2, seed=5)
        assert [e["return"] for e in got["episodes"]] == [float(r) for r in want.returns]
    worst = _cli_json(main, tmp_path, "worst", "--threat", "pr-mdp", "--attack", "worst", "--budget", "0.3")
    assert worst["config"]["kind"] == "pr-mdp" and set(worst["attacks"]) == {"random", "universal"}
    per_attack = np.array([[e["return"] for e in worst["attacks"][n]["episodes"]] for n in ("random", "universal")])
    assert [e["return"] for e in worst["episodes"]] == list(per_attack.min(axis=0))
