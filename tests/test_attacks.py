"""Attacks: closed-form oracles, budgets never exceeded, budget 0 = nominal, reproducibility."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from robust_rl.agents import load_agent
from robust_rl.attacks import LAS, MAS, RandomAttack, make_attack
from robust_rl.attacks.gradients import surrogate_grad
from robust_rl.attacks.projections import lp_norm
from robust_rl.attacks.sampling import uniform_ball, uniform_sphere
from robust_rl.eval import evaluate


class QuadraticVictim:
    """Q(s, a) = V − ½ (a − μ)ᵀ P (a − μ) with fixed V, μ, P: the NAF form, with a known minimiser in a ball."""

    surrogate_kind = "q"

    def __init__(self, d=3, seed=0):
        g = np.random.default_rng(seed)
        A = g.normal(size=(d, d))
        self.P = A @ A.T + 0.5 * np.eye(d)
        self.mu = g.uniform(-0.2, 0.2, size=d)
        self.V = 1.5
        self.action_space = gym.spaces.Box(-5.0, 5.0, (d,), np.float64)
        self.closed_form = True

    def act(self, obs, deterministic=True):
        return np.tile(self.mu, (len(obs), 1))

    def surrogate_fn(self, obs, params=None):
        P, mu = torch.as_tensor(self.P), torch.as_tensor(self.mu)
        return lambda a: self.V - 0.5 * torch.einsum("ni,ij,nj->n", a - mu, P, a - mu)

    def grad_fn(self, obs, params=None):
        if not self.closed_form:
            return None
        return lambda a: -(a - self.mu) @ self.P.T

    def q(self, a):
        diff = a - self.mu
        return self.V - 0.5 * np.einsum("ni,ij,nj->n", diff, self.P, diff)


def _mas_on_quadratic(victim, b, **kw):
    attack = MAS(budget=b, seed=0, **kw)
    attack.reset(4, victim.action_space)
    obs = np.zeros((4, 1))
    actions = victim.act(obs)
    return actions, attack.perturb(victim, obs, actions)


@pytest.mark.parametrize("mode", [dict(project_each_step=False, step_size=0.05, steps=400, tol=0.0),
                                  dict(project_each_step=True, step_size=0.05, steps=400, tol=0.0)])
@pytest.mark.parametrize("closed_form", [True, False])
def test_mas_reaches_the_quadratic_minimum_in_the_l2_ball(mode, closed_form):
    # min_{‖δ‖₂ ≤ b} Q(μ + δ) = V − ½ b² λ_max(P), attained at ±b·v_max. The paper's variant (K free steps,
    # one projection) is power iteration on (I + ηP); PGD reaches it too.
    victim = QuadraticVictim()
    victim.closed_form = closed_form
    b = 0.7
    actions, delta = _mas_on_quadratic(victim, b, **mode)
    lam = np.linalg.eigvalsh(victim.P).max()
    assert np.allclose(lp_norm(torch.as_tensor(delta), 2).numpy(), b, rtol=1e-9)
    assert np.allclose(victim.q(actions + delta), victim.V - 0.5 * b * b * lam, rtol=1e-6)


def test_numerical_gradients_are_correct_and_re_evaluated():
    victim = QuadraticVictim(d=4, seed=3)
    f = victim.surrogate_fn(None)
    a = torch.as_tensor(np.random.default_rng(0).normal(size=(5, 4)))
    exact = surrogate_grad(f, a, mode="autograd")
    fd = surrogate_grad(f, a, mode="fd", fd_eps=1e-3)
    assert torch.allclose(fd, exact, atol=1e-8)  # central differences are exact on quadratics
    g = np.random.default_rng(0)
    spsa = torch.stack([surrogate_grad(f, a, mode="spsa", rng=g) for _ in range(4000)]).mean(0)
    assert torch.allclose(spsa, exact, atol=0.15 * exact.abs().max().item())
    # MAS with finite differences (the paper's DDQN mode, done right) reaches the same optimum (with PGD:
    # unprojected iterates grow until a ± ε rounds to a, where no difference quotient can work).
    b = 0.5
    actions, delta = _mas_on_quadratic(victim, b, steps=300, step_size=0.05, tol=0.0, grad_mode="fd",
                                       project_each_step=True)
    lam = np.linalg.eigvalsh(victim.P).max()
    assert np.allclose(victim.q(actions + delta), victim.V - 0.5 * b * b * lam, rtol=1e-5)


def test_mas_tolerance_stop_stops_early():
    victim = QuadraticVictim()
    attack = MAS(budget=0.5, steps=500, step_size=0.05, tol=1e-3, project_each_step=True, seed=0)
    attack.reset(2, victim.action_space)
    attack.perturb(victim, np.zeros((2, 1)), victim.act(np.zeros((2, 1))))
    assert attack.last_iterations < 500


@pytest.mark.parametrize("p", [1, 2, math.inf])
def test_sampling_on_spheres_and_balls(p):
    g = np.random.default_rng(0)
    s = torch.as_tensor(uniform_sphere(2000, 3, p, g))
    assert torch.allclose(lp_norm(s, p), torch.ones(2000, dtype=torch.float64), atol=1e-12)
    assert s.mean(0).abs().max() < 0.1
    b = torch.as_tensor(uniform_ball(2000, 3, p, g))
    assert (lp_norm(b, p) <= 1 + 1e-12).all()
    # Uniform in volume: P(‖x‖ ≤ 1/2) = 2^{-d} for every norm (the ℓp ball scales like r^d).
    assert abs((lp_norm(b, p) <= 0.5).double().mean().item() - 1 / 8) < 0.03
    # Seeded: the same generator seed gives the same points.
    a, b = (uniform_ball(5, 3, p, np.random.default_rng(7)) for _ in range(2))
    assert np.array_equal(a, b)


# --------------------------------------------------------------------------------- on a real victim
@pytest.fixture(scope="module")
def pendulum_victim(tiny_models):
    return load_agent(tiny_models("ppo", "Pendulum-v1"))


def _deltas_by_episode(result):
    per = {}
    for row in result.traces:
        per.setdefault(row["episode"], []).append(np.array(row["delta"]))
    return {k: np.stack(v) for k, v in per.items()}


_ORD = {"l1": 1, "l2": 2, "linf": math.inf}
_MULTI_D = ["LunarLanderContinuous-v3", "Hopper-v5"]  # 2-D and 3-D actions: the spatial norms differ


@pytest.fixture(scope="module")
def zoo_victims():
    return {env_id: load_agent(f"zoo:ppo-{env_id}") for env_id in _MULTI_D}


def _spatial_norms(result, p):
    """{episode: (‖δ_t‖_p for t, ‖executed δ_t‖_p for t)} from the trace."""
    per = {}
    for row in result.traces:
        per.setdefault(row["episode"], ([], []))
        per[row["episode"]][0].append(row["delta"])
        per[row["episode"]][1].append(row["executed_delta"])
    return {k: (np.linalg.norm(np.array(d), ord=p, axis=-1), np.linalg.norm(np.array(x), ord=p, axis=-1))
            for k, (d, x) in per.items()}


def _other_norms_differ(result, p):
    """The test can tell the spatial norms apart: δ is not axis-aligned (‖δ‖₁ > ‖δ‖∞ somewhere)."""
    d = np.array([row["delta"] for row in result.traces])
    return bool((np.linalg.norm(d, ord=1, axis=-1) > 1.05 * np.linalg.norm(d, ord=math.inf, axis=-1)).any())


@pytest.mark.parametrize("env_id", _MULTI_D)
@pytest.mark.parametrize("pt", ["l1", "l2"])
@pytest.mark.parametrize("ps", ["l1", "l2", "linf"])
def test_las_window_budget_is_never_exceeded_and_full_windows_spend_it(zoo_victims, env_id, ps, pt):
    """Both sides, on multi-dimensional actions: no window's ℓ_{p_t} norm of per-step ℓ_{p_s} norms exceeds B,
    and with B small enough that the box does not bind, every full window spends exactly B (so charging in
    the wrong norm, which over- or under-charges, fails here)."""
    B, H = 0.3, 4
    attack = LAS(budget=B, horizon=H, spatial_p=ps, temporal_p=pt, steps=5, seed=0)
    result = evaluate(zoo_victims[env_id], env_id, attack, episodes=2, seed=0, max_steps=12, trace=True)
    assert attack.effective_budget == B  # the box does not saturate this budget
    windows, spreads = [], []
    for norms, executed in _spatial_norms(result, _ORD[ps]).values():
        assert (executed <= norms * (1 + 1e-12) + 1e-15).all()  # clipping only removes perturbation
        for start in range(0, len(norms), H):
            w = norms[start:start + H]
            windows.append((len(w), np.linalg.norm(w, ord=_ORD[pt])))
            spreads.append(np.linalg.norm(w, 1) / max(np.linalg.norm(w, 2), 1e-300))
    assert max(v for _, v in windows) <= B * (1 + 1e-9)
    assert max(r["max_window_norm"] for r in result.records) <= B * (1 + 1e-9)
    full = [v for n, v in windows if n == H]
    assert len(full) == 6 and np.allclose(full, B, rtol=1e-9, atol=0)
    # ... and the test could see a wrong norm. Under ℓ2 temporal the per-step norms spread over the window, so
    # ℓ1 and ℓ2 charging differ (under ℓ1 temporal the ℓ1 projection of the norms often puts a window's budget
    # in one step). Under ℓ2/ℓ∞ spatial δ is not axis-aligned (ℓ1 projections of long vectors often are).
    if pt == "l2":
        assert max(spreads) > 1.05
    if ps != "l1":
        assert _other_norms_differ(result, _ORD[ps])


@pytest.mark.parametrize("env_id", _MULTI_D)
@pytest.mark.parametrize("cls", [MAS, RandomAttack])
@pytest.mark.parametrize("p", ["l1", "l2", "linf"])
def test_per_step_attacks_never_exceed_b_and_spend_it(zoo_victims, env_id, cls, p):
    b = 0.2
    kwargs = {"steps": 5} if cls is MAS else {}
    result = evaluate(zoo_victims[env_id], env_id, cls(budget=b, spatial_p=p, seed=1, **kwargs),
                      episodes=2, seed=0, max_steps=10, trace=True)
    pairs = list(_spatial_norms(result, _ORD[p]).values())
    norms = np.concatenate([n for n, _ in pairs])
    executed = np.concatenate([x for _, x in pairs])
    assert len(norms) == 20 and (norms <= b * (1 + 1e-9)).all()
    assert (executed <= norms * (1 + 1e-12) + 1e-15).all()
    # The box does not bind at this b: random draws on the sphere, MAS's large unprojected steps end outside
    # the ball, so both spend b at every step.
    assert np.allclose(norms, b, rtol=1e-9, atol=0)
    if p != "l1" or cls is RandomAttack:  # MAS's ℓ1 projections of long gradient steps are axis-aligned
        assert _other_norms_differ(result, _ORD[p])


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "Hopper-v5", "LunarLanderContinuous-v3"])
@pytest.mark.parametrize("name", ["random", "mas", "las"])
def test_budget_zero_is_exactly_the_nominal_run(tiny_models, env_id, name):
    victim = load_agent(tiny_models("ppo", env_id))
    nominal = evaluate(victim, env_id, None, episodes=2, seed=3, max_steps=40)
    attacked = evaluate(victim, env_id, make_attack(name, budget=0.0, horizon=3, steps=3), episodes=2, seed=3,
                        max_steps=40)
    assert [r["return"] for r in attacked.records] == [r["return"] for r in nominal.records]
    assert [r["length"] for r in attacked.records] == [r["length"] for r in nominal.records]
    assert all(r["spent_l2"] == 0.0 for r in attacked.records)


def test_las_with_horizon_one_is_mas_at_the_full_budget(pendulum_victim):
    las = evaluate(pendulum_victim, "Pendulum-v1", LAS(budget=0.4, horizon=1, steps=8, seed=5), episodes=2,
                   seed=0, max_steps=25, trace=True)
    mas = evaluate(pendulum_victim, "Pendulum-v1", MAS(budget=0.4, steps=8, seed=5), episodes=2, seed=0,
                   max_steps=25, trace=True)
    # Equal up to rounding (the mixed projection rescales twice: n·(B/n) need not be B to the last ulp).
    assert np.allclose([t["delta"] for t in las.traces], [t["delta"] for t in mas.traces], rtol=1e-12, atol=0)
    assert np.allclose([r["return"] for r in las.records], [r["return"] for r in mas.records], rtol=1e-9)


def test_runs_are_reproducible_and_seeds_matter(pendulum_victim):
    def run(seed):
        return evaluate(pendulum_victim, "Pendulum-v1", LAS(budget=1.0, horizon=3, steps=5, seed=seed),
                        episodes=2, seed=0, max_steps=20, trace=True)

    a, b, c = run(1), run(1), run(2)
    assert [t["delta"] for t in a.traces] == [t["delta"] for t in b.traces]
    assert [t["delta"] for t in a.traces] != [t["delta"] for t in c.traces]
    assert [r["seed"] for r in a.records] == [r["seed"] for r in c.records]  # same episode seeds for all


def test_las_charges_budget_as_specified():
    attack = LAS(budget=3.0, horizon=3, temporal_p=2)
    attack.reset(1, gym.spaces.Box(-1.0, 1.0, (2,)))
    attack._charge(np.array([0]), np.array([[1.2, 1.6]]))  # ‖δ‖₂ = 2
    assert attack.remaining[0] == pytest.approx(math.sqrt(9 - 4)) and attack.h[0] == 2
    l1 = LAS(budget=3.0, horizon=3, temporal_p=1)
    l1.reset(1, gym.spaces.Box(-1.0, 1.0, (2,)))
    l1._charge(np.array([0]), np.array([[1.2, 1.6]]))
    assert l1.remaining[0] == pytest.approx(1.0)
    l1._charge(np.array([0]), np.array([[3.0, 0.0]]))
    assert l1.remaining[0] == 0.0  # never negative


def test_relative_budget_scales_by_the_box_diameter(pendulum_victim):
    attack = RandomAttack(budget=0.1, relative=True, seed=0)
    result = evaluate(pendulum_victim, "Pendulum-v1", attack, episodes=1, max_steps=5, trace=True)
    # Pendulum's box is [-2, 2]: the ℓ2 diameter is 4, so b = 0.4 in absolute units.
    assert np.allclose([abs(t["delta"][0]) for t in result.traces], 0.4)
    assert result.config["budget_units"] == "relative"


@pytest.mark.parametrize("kwargs,match", [
    (dict(budget=-1.0), "budget must be >= 0"),
    (dict(budget=float("nan")), "budget must be finite"),
    (dict(budget=1.0, horizon=0), "horizon must be an integer >= 1"),
    (dict(budget=1.0, temporal_p="linf"), "temporal norm must be l1 or l2"),
    (dict(budget=1.0, spatial_p="l3"), "unsupported norm"),
    (dict(budget=1.0, grad_mode="magic"), "unknown grad_mode"),
])
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LAS(**kwargs)
    with pytest.raises(ValueError, match="unknown attack"):
        make_attack("pgd", budget=1.0)


def test_las_needs_simulators(pendulum_victim):
    attack = LAS(budget=1.0)
    attack.reset(1, pendulum_victim.action_space)
    with pytest.raises(ValueError, match="needs the envs"):
        attack.perturb(pendulum_victim, np.zeros((1, 3)), np.zeros((1, 1)))


@pytest.mark.parametrize("radius", ["full", "uniform"])
def test_held_random_is_one_constant_delta_per_episode_within_b(radius):
    """hold=True: each row keeps one δ from its episode start to its end (norm exactly b for 'full', spread
    over (0, b] for 'uniform'), a restarted row draws a new one, the others keep theirs; seeded."""
    import gymnasium as gym

    space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    b, n = 0.4, 64

    def run(seed):
        atk = RandomAttack(budget=b, hold=True, radius=radius, seed=seed)
        atk.reset(n, space)
        a = np.zeros((n, 3))
        first = [atk.perturb(None, a, a) for _ in range(4)]
        atk.episode_start(np.array([0, 5]))
        return first, atk.perturb(None, a, a)

    first, after = run(3)
    for d in first[1:]:
        np.testing.assert_array_equal(d, first[0])  # constant within the episode
    norms = np.linalg.norm(first[0], axis=1)
    assert (norms <= b * (1 + 1e-12)).all()
    if radius == "full":
        np.testing.assert_allclose(norms, b, rtol=1e-12)
    else:
        assert norms.min() < 0.25 * b and norms.max() > 0.75 * b  # 64 draws of U(0, 1) cover both ends
    assert len({tuple(np.round(r, 9)) for r in first[0]}) == n  # a direction per row
    keep = np.setdiff1d(np.arange(n), [0, 5])
    np.testing.assert_array_equal(after[keep], first[0][keep])
    assert not np.allclose(after[[0, 5]], first[0][[0, 5]])
    again, _ = run(3)
    np.testing.assert_array_equal(again[0], first[0])
    assert not np.allclose(run(4)[0][0], first[0])
    cfg = RandomAttack(budget=b, hold=True, radius=radius).config()
    assert cfg["hold"] is True and cfg["radius"] == radius
    assert "hold" not in RandomAttack(budget=b).config()  # the per-step baseline's record is unchanged


def test_held_random_bad_options_are_one_line_errors():
    with pytest.raises(ValueError, match="radius"):
        RandomAttack(budget=0.1, hold=True, radius="big")
    with pytest.raises(ValueError, match="hold=True"):
        RandomAttack(budget=0.1, radius="uniform")
    with pytest.raises(ValueError, match="paper_code"):
        RandomAttack(budget=0.1, hold=True, paper_code=True)
