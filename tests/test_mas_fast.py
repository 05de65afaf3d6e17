"""MAS's one-episode fast path and the Gaussian victim's gradient give the same numbers, bit for bit, as the code
they replaced. The replaced routines are kept here verbatim (the commit before: the victim's ``grad_fn``
closure, MAS's ``_perturb``); the array loop they ran is ``descend``'s own numpy loop, for a gradient without
row terms. They are compared with the new code over many random
states, every branch (one row / several rows, d below and above the one-row limit, density / log-density,
random start or not, projected iterates, tol = 0, overflowing and underflowing densities), and over seeded
``evaluate`` runs."""

import math

import numpy as np
import pytest
from gymnasium.spaces import Box

from robust_rl.agents import load_agent
from robust_rl.agents.gaussian_grad import GaussianGrad
from robust_rl.agents.victims import GaussianPolicyVictim, Victim
from robust_rl.attacks import MAS
from robust_rl.attacks.gradients import _descend_np, descend, gaussian_descend_row
from robust_rl.attacks.projections import project_lp_ball_np
from robust_rl.attacks.sampling import uniform_ball


# -- references: the code before (verbatim) --------------------------------------------------------------------
def _old_grad_fn(victim, obs, params=None):
    if victim.policy.squash_output:
        return None
    mean, std = victim.params(obs) if params is None else params
    inv_var = 1.0 / (std * std)
    density = victim.surrogate_kind == "density"
    const = -np.log(std).sum(-1) - 0.5 * mean.shape[-1] * np.log(2 * np.pi) if density else 0.0

    def grad(a: np.ndarray) -> np.ndarray:
        diff = a - mean
        g = -diff * inv_var  # ∇ log p
        if density:  # ∇ p = p ∇ log p
            g *= np.exp(const - 0.5 * (diff * diff * inv_var).sum(-1))[:, None]
        return g

    return grad


def _old_descend_np(grad, start, *, steps, step_size, project, tol):
    """The array loop the one-row path replaced: ``descend``'s numpy loop itself (the closures above carry no
    row terms, so it never takes the one-row path)."""
    assert getattr(grad, "row_terms", None) is None
    return _descend_np(grad, start, steps=steps, step_size=step_size, project=project, tol=tol)


class _OldMAS(MAS):
    """MAS with the replaced ``_perturb`` (verbatim; its objective is the replaced victim gradient)."""

    def _perturb(self, victim, obs, actions, rows, sims):
        b = self.effective_budget
        a = np.asarray(actions, dtype=np.float64)
        start = a
        if self.random_start:
            r0 = b if self.init_radius is None else self.init_radius * self.scale
            start = a + r0 * uniform_ball(a.shape[0], a.shape[1], self.spatial_p, self.rng)
        project = None
        if self.project_each_step:
            def project(x):
                return a + project_lp_ball_np(x - a, b, self.spatial_p)
        grad = _old_grad_fn(victim, obs, None) if self.grad_mode == "autograd" else None
        assert grad is not None
        final, self.last_iterations = _old_descend_np(grad, start, steps=self.steps, step_size=self.step_size,
                                                      project=project, tol=self.tol)
        return final - a


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and \
        np.array_equal(np.signbit(a), np.signbit(b))


@pytest.fixture(scope="module")
def victim_factory(tiny_models):
    path = tiny_models("ppo", "Pendulum-v1")

    def make(kind="density"):
        victim = load_agent(path, surrogate=kind)
        assert isinstance(victim, GaussianPolicyVictim) and not victim.policy.squash_output
        return victim

    return make


# -- the victim's gradient --------------------------------------------------------------------------------------
def _gaussians(rng, d, m):
    """(mean, std, points): σ from tiny (density overflows) to large, points near and far (density underflows)."""
    for log_std in (-1.0, -3.0, 0.5, -8.0):
        std_row = np.exp(log_std + 0.5 * rng.standard_normal(d))
        std = np.broadcast_to(std_row, (m, d)).copy()  # as the victim's params: σ state-independent
        mean = rng.standard_normal((m, d))
        for scale in (0.0, 1e-3, 0.1, 1.0, 5.0, 40.0):
            yield mean, std, mean + scale * rng.standard_normal((m, d)) * std_row


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("kind", ["density", "log_density"])
def test_gradient_is_bit_identical_to_the_replaced_closure(victim_factory, kind):
    victim = victim_factory(kind)
    rng = np.random.default_rng(0)
    obs = np.zeros((1, 3))
    rows_checked = 0
    for d in range(1, 11):
        for m in (1, 3):
            for mean, std, a in _gaussians(rng, d, m):
                want = _old_grad_fn(victim, obs, (mean, std))
                got = victim.grad_fn(obs, (mean, std))
                assert _same(got(a), want(a)), (d, m)
                terms = got.row_terms()
                assert (terms is not None) == (m == 1 and d <= GaussianGrad.ROW_MAX_DIM)
                for eta in (3.0, 0.05) if terms is not None else ():  # one step of the array loop: a − η ∇
                    if np.isfinite(a - eta * want(a)).all():
                        one = gaussian_descend_row(terms, a[0].tolist(), steps=1, step_size=eta, tol=0.0)
                        assert _same(np.array([one[0]]), a - eta * want(a)) and one[1] == 1, (d, a)
                        rows_checked += 1
                # the same σ again (the cached constants) and another σ (recomputed)
                std2 = std * 1.5
                assert _same(victim.grad_fn(obs, (mean, std2))(a), _old_grad_fn(victim, obs, (mean, std2))(a))
    assert rows_checked > 100


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_gradient_keeps_non_finite_values_as_before(victim_factory):
    victim = victim_factory()
    mean, std = np.zeros((1, 3)), np.full((1, 3), 0.2)
    for bad in (np.inf, -np.inf, np.nan):
        a = np.array([[0.1, bad, -0.3]])
        want = _old_grad_fn(victim, None, (mean, std))(a)
        got = victim.grad_fn(None, (mean, std))
        assert _same(got(a), want)
        with pytest.raises(ValueError, match="non-finite"):  # as the array loop
            gaussian_descend_row(got.row_terms(), a[0].tolist(), steps=1, step_size=3.0, tol=0.0)
        with pytest.raises(ValueError, match="non-finite"):
            _old_descend_np(_old_grad_fn(victim, None, (mean, std)), a, steps=1, step_size=3.0, project=None,
                            tol=0.0)
    zero_std = np.array([[0.2, 0.0, 0.1]])  # 1/σ² = inf
    a = np.array([[0.1, 0.0, -0.3]])
    want = _old_grad_fn(victim, None, (mean, zero_std))(a)
    assert _same(victim.grad_fn(None, (mean, zero_std))(a), want)


def test_cached_terms_follow_sigma_and_surrogate(victim_factory):
    victim = victim_factory()
    mean, std = np.zeros((1, 2)), np.full((1, 2), 0.3)
    a = np.array([[0.2, -0.1]])
    first = victim.grad_fn(None, (mean, std))(a)
    std[0, 0] = 0.6  # the same array written in place: its bytes differ, the terms are recomputed
    assert _same(victim.grad_fn(None, (mean, std))(a), _old_grad_fn(victim, None, (mean, std))(a))
    assert not _same(victim.grad_fn(None, (mean, std))(a), first)
    victim.surrogate_kind = "log_density"
    assert _same(victim.grad_fn(None, (mean, std))(a), _old_grad_fn(victim, None, (mean, std))(a))
    inv_var = victim.grad_fn(None, (mean, std)).inv_var
    with pytest.raises(ValueError):  # the cached terms are read-only
        inv_var[0, 0] = 1.0


def test_params_cache_check_is_the_same_as_before(victim_factory):
    """The byte comparison serves the cached terms exactly when ``Victim.params`` did, and the same values."""
    victim = victim_factory()
    obs = np.random.default_rng(4).standard_normal((2, 3))
    obs[0, 1] = 0.0
    signed = obs.copy()
    signed[0, 1] = -0.0  # equal values, other bytes: served by the fallback (np.array_equal), as before
    cases = [(obs.copy(), True), (signed, True), (obs + 1e-12, False), (obs.astype(np.float32), False),
             (obs[:1].copy(), False), (obs.tolist(), True)]
    for other, hit in cases:
        got = []
        for fn in (Victim.params, GaussianPolicyVictim.params):
            victim.act(obs)
            cache = victim._cache
            out = fn(victim, other)
            assert (out is cache[1]) == hit and victim._cache is None  # single use, as before
            got.append(out)
        assert all(_same(x, y) for x, y in zip(*got))
    nan = obs.copy()
    nan[1, 2] = np.nan  # the one case that differs: equal bytes are served, where array_equal recomputed
    victim.act(nan)
    served = GaussianPolicyVictim.params(victim, nan.copy())
    assert all(_same(x, y) for x, y in zip(served, victim._params_raw(nan)))


# -- MAS ----------------------------------------------------------------------------------------------------------
class _StateVictim:
    """Wraps a tiny Gaussian victim so its per-state terms have d dimensions: μ(s) = W s, σ fixed (as PPO's)."""

    def __init__(self, victim, d, rng, log_std):
        self.v, self.W = victim, rng.standard_normal((victim.observation_space.shape[0], d))
        self.std = np.exp(log_std + 0.3 * rng.standard_normal(d))

        def params_raw(obs):
            mean = np.asarray(obs, dtype=np.float64) @ self.W
            return mean, np.broadcast_to(self.std, mean.shape).copy()

        victim._params_raw = params_raw


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("options", [
    {}, {"tol": 0.0, "steps": 6}, {"random_start": False}, {"init_radius": 0.3}, {"project_each_step": True},
    {"step_size": 0.05, "steps": 40}, {"relative": True}, {"steps": 1},
])
@pytest.mark.parametrize("kind", ["density", "log_density"])
def test_mas_is_bit_identical_to_the_replaced_perturb(victim_factory, options, kind):
    victim = victim_factory(kind)
    rng = np.random.default_rng(len(options) * 7 + len(kind))
    fast_rows = 0
    for d, m, log_std in ((3, 1, -1.5), (1, 1, -1.0), (2, 1, -1.0), (4, 1, -0.5), (5, 1, -2.5), (7, 1, -2.0),
                          (6, 1, 0.0), (8, 1, -1.5), (3, 4, -1.5)):
        _StateVictim(victim, d, rng, log_std)
        space = Box(-1.0, 1.0, (d,))
        budget = 0.1 if options.get("relative") else 0.6
        new, old = MAS(budget=budget, seed=3, **options), _OldMAS(budget=budget, seed=3, **options)
        new.reset(m, space)
        old.reset(m, space)
        for t in range(40):
            obs = rng.standard_normal((m, 3)) * 0.5
            actions = np.clip(victim._params_raw(obs)[0], -1, 1)
            if t % 2:  # as after ``act``: the cached terms (the byte check) serve the gradient
                victim._cache = (obs.copy(), victim._params_raw(obs))
            want = old.perturb(victim, obs, actions)
            victim._cache = (obs.copy(), victim._params_raw(obs)) if t % 2 else None
            got = new.perturb(victim, obs, actions)
            assert _same(got, want), (d, m, t)
            assert new.last_iterations == old.last_iterations
            fast_rows += m == 1 and d <= GaussianGrad.ROW_MAX_DIM and not options.get("project_each_step")
    assert fast_rows > 0 or options.get("project_each_step")


def test_mas_one_row_descent_takes_the_python_path(victim_factory, monkeypatch):
    """The fast path is the one exercised above (a rewrite that silently fell back would pass them trivially)."""
    import robust_rl.attacks.mas as mas

    victim = victim_factory()
    _StateVictim(victim, 3, np.random.default_rng(0), -1.5)
    calls = []
    monkeypatch.setattr(mas, "gaussian_descend_row", lambda *a, **k: calls.append(1) or (list(a[1]), 1))
    attack = MAS(budget=0.5, seed=0)
    attack.reset(1, Box(-1.0, 1.0, (3,)))
    attack.perturb(victim, np.ones((1, 3)), np.zeros((1, 3)))
    assert calls == [1]


@pytest.mark.parametrize("kind", ["density", "log_density"])
def test_descend_with_a_gaussian_gradient_is_the_replaced_loop(victim_factory, kind):
    """``descend`` on one row (the Python-float row loop) against the array loop, d = 1 .. ROW_MAX_DIM."""
    victim = victim_factory(kind)
    rng = np.random.default_rng(9)
    compiled = 0
    for d in range(1, GaussianGrad.ROW_MAX_DIM + 2):
        for mean, std, a in _gaussians(rng, d, 1):
            grad_new, grad_old = victim.grad_fn(None, (mean, std)), _old_grad_fn(victim, None, (mean, std))
            compiled += grad_new.row_terms() is not None
            for tol, steps, eta in ((1e-4, 25, 3.0), (0.0, 5, 3.0), (1e3, 3, 3.0), (1e-6, 40, 0.05)):
                with np.errstate(all="ignore"):
                    try:
                        want = _old_descend_np(grad_old, a, steps=steps, step_size=eta, project=None, tol=tol)
                    except ValueError:
                        with pytest.raises(ValueError, match="non-finite"):
                            descend(None, a, steps=steps, step_size=eta, tol=tol, grad_np=grad_new)
                        continue
                    got = descend(None, a, steps=steps, step_size=eta, tol=tol, grad_np=grad_new)
                assert _same(got[0], want[0]) and got[1] == want[1], (d, tol, steps)
    assert compiled == GaussianGrad.ROW_MAX_DIM * 24


@pytest.mark.parametrize("n_envs", [1, 2])
def test_seeded_mas_evaluate_is_bit_identical_to_the_replaced_code(tiny_models, monkeypatch, n_envs):
    """A real (tiny, untrained) PPO Hopper victim: every δ and return of a seeded evaluate() as before."""
    from robust_rl.eval import evaluate

    victim = load_agent(tiny_models("ppo", "Hopper-v5"))
    runs = []
    for attack in (MAS(budget=0.4, seed=1), _OldMAS(budget=0.4, seed=1)):
        if isinstance(attack, _OldMAS):
            monkeypatch.setattr(GaussianPolicyVictim, "params", Victim.params)
        result = evaluate(victim, "Hopper-v5", attack, episodes=2, seed=3, n_envs=n_envs, max_steps=60, trace=True)
        runs.append((np.array([t["delta"] for t in result.traces]), [r["return"] for r in result.records]))
    (d_new, r_new), (d_old, r_old) = runs
    assert len(d_new) > 20 and _same(d_new, d_old) and r_new == r_old
    assert math.isfinite(r_new[0])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_numpy_exp_of_a_float_is_its_exp_of_an_array():
    """The one-row step takes p = exp(...) of a Python float through numpy (never math.exp, which differs in the
    last bit for a few percent of inputs): numpy runs the same loop for a 0-d array as for the array path."""
    rng = np.random.default_rng(11)
    x = np.concatenate([rng.uniform(-30.0, 5.0, 20000), rng.uniform(-746.0, 710.0, 5000), [0.0, -0.0, 1e-300]])
    want = np.exp(x)
    got = np.array([np.exp(v).item() for v in x.tolist()])
    assert _same(got, want)


def test_ball_start_is_uniform_balls_point(victim_factory):
    """The one-row descent's random start is a + r · uniform_ball's point (the same draws), δ = â − a, and a
    direction of the wrong length is refused."""
    victim = victim_factory()
    rng = np.random.default_rng(12)
    for d in range(1, GaussianGrad.ROW_MAX_DIM + 1):
        for _ in range(30):
            mean, std = rng.standard_normal((1, d)), np.exp(rng.uniform(-2, 0, (1, d)))
            a, r = mean + 0.1 * rng.standard_normal((1, d)), rng.uniform(0.0, 2.0)
            g1, g2 = np.random.default_rng(d), np.random.default_rng(d)
            start = a + r * uniform_ball(1, d, 2, g1)
            want = _old_descend_np(_old_grad_fn(victim, None, (mean, std)), start, steps=25, step_size=3.0,
                                   project=None, tol=1e-4)
            z, u = g2.standard_normal((1, d)).tolist()[0], (g2.random((1, 1)) ** (1.0 / d)).item()
            got = gaussian_descend_row(victim.grad_fn(None, (mean, std)).row_terms(), a[0].tolist(), steps=25,
                                       step_size=3.0, tol=1e-4, ball=(z, r, u))
            assert _same(np.array([got[0]]), want[0] - a) and got[1] == want[1]
    with pytest.raises(ValueError, match="coordinates"):
        gaussian_descend_row(victim.grad_fn(None, (mean, std)).row_terms(), a[0].tolist(), steps=1, step_size=1.0,
                             tol=0.0, ball=([1.0] * (d + 1), 1.0, 1.0))
