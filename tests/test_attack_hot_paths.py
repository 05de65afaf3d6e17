"""The per-step hot paths of the attacks (projection, descent, base ``perturb``, learned adversary) give the
same numbers, bit for bit, as the plain implementations they replaced: those are kept here as references
(verbatim, before the hot-path work), and every fast path is compared with them on inputs that exercise its
branches (inside / outside / mixed rows, zero rows, overflow, per-row radii, early stops)."""

import math

import numpy as np
import pytest

from robust_rl.attacks.gradients import descend
from robust_rl.attacks.projections import project_lp_ball_np


# -- references (the code before the hot-path work) ------------------------------------------------------------
def _project_reference(x, radius, p):
    order = float(p)
    x = np.asarray(x, dtype=np.float64)
    if not np.isfinite(x).all():
        raise ValueError(f"input to project_lp_ball contains {'NaN' if np.isnan(x).any() else 'inf'}; "
                         "check the victim's outputs and the attack's step size")
    if isinstance(radius, float | int) and not isinstance(radius, bool):
        if not (math.isfinite(radius) and radius >= 0):
            raise ValueError(f"radius must be finite and >= 0, got {radius}; budgets are non-negative")
        r = float(radius)
    else:
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), x.shape[:-1])
        if not np.isfinite(r).all() or (r < 0).any():
            raise ValueError(f"radius must be finite and >= 0, got {np.min(r)}; budgets are non-negative")
    if x.shape[-1] == 0:
        return x.copy()
    r_col = r if isinstance(r, float) else r[..., None]
    if order == math.inf:
        return np.clip(x, -r_col, r_col)
    if order == 2.0:
        norm = np.sqrt((x * x).sum(-1))[..., None]
        return x * np.where(norm > r_col, r_col / np.where(norm > 0.0, norm, 1.0), 1.0)
    if isinstance(r, float):
        r = np.full(x.shape[:-1], r)
    norm = np.abs(x).sum(-1)
    outside = norm > r
    out = x.copy()
    if outside.any():
        xo, ro = x[outside], r[outside]
        u = -np.sort(-np.abs(xo), axis=-1)
        css = np.cumsum(u, axis=-1)
        j = np.arange(1, x.shape[-1] + 1)
        cond = u - (css - ro[:, None]) / j > 0
        last = np.argmax(cond * j, axis=-1)
        theta = (css[np.arange(len(xo)), last] - ro) / (last + 1)
        proj = np.sign(xo) * np.maximum(np.abs(xo) - theta[:, None], 0.0)
        proj[ro == 0] = 0.0
        out[outside] = proj
    return out


def _descend_reference(grad, start, *, steps, step_size, project, tol):
    a = np.array(start, dtype=np.float64)
    active = np.ones(a.shape[0], dtype=bool)
    it = 0
    for it in range(1, steps + 1):  # noqa: B007
        new = a - step_size * grad(a)
        if project is not None:
            new = project(new)
        if tol > 0:
            moved = np.abs(new - a).max(-1) if a.shape[-1] else np.zeros(a.shape[0])
            if active.all():
                a = new
            else:
                a[active] = new[active]
            active &= moved >= tol
            if not active.any():
                break
        else:
            a = new
    if not np.isfinite(a).all():
        raise ValueError("non-finite")
    return a, it


def _same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b) and \
        np.array_equal(np.signbit(a), np.signbit(b))


def _cases(rng):
    """(x, radius) pairs over the projection's branches."""
    yield rng.standard_normal((1, 3)), 0.6  # one row, outside
    yield 0.01 * rng.standard_normal((1, 3)), 0.6  # one row, inside
    yield rng.standard_normal((7, 3)) * np.exp(rng.standard_normal((7, 1))), 1.0  # mixed rows
    yield rng.standard_normal((7, 3)) * 10, 0.5  # all outside
    yield rng.standard_normal((4, 5)), rng.uniform(0, 2, 4)  # a radius per row (as LAS / learned charge)
    yield rng.standard_normal((4, 5)), np.array([0.0, 1.0, 0.0, 3.0])  # spent windows
    yield rng.standard_normal((2, 6, 3)), rng.uniform(0, 2, (2, 6))  # batched windows (mixed ball)
    yield rng.standard_normal((3, 4)), rng.uniform(0, 2, (3, 1))[:, 0][:, None][:, 0]  # a strided radius view
    yield np.array([[0.0, -0.0, 0.0], [-0.0, 0.0, 0.0]]), 0.3  # zeros keep their signs
    yield np.array([[1e200, -1e200, 3.0], [0.1, 0.2, 0.0]]), 1.0  # squares overflow: still projected
    yield np.zeros((0, 3)), 1.0
    yield np.zeros((3, 0)), 1.0
    yield rng.standard_normal((5, 2)).astype(np.float32), 0.4  # cast to float64
    yield rng.standard_normal((3, 2)), 0  # integer radius 0
    yield rng.standard_normal((1, 4)), np.array([0.2])  # one row, a per-row radius (a single episode's window)
    yield 0.01 * rng.standard_normal((1, 4)), np.array([0.2])
    yield rng.standard_normal((1, 4)), np.float64(0.2)
    yield rng.standard_normal((1, 4)), np.array(0.0)
    yield rng.standard_normal(4), 0.5  # a single vector
    yield np.array([[1e200, -1e200, 3.0]]), 1.0  # one row whose squares overflow
    yield np.array([[-0.0, 0.0, -0.0]]), 0.0


@pytest.mark.filterwarnings("ignore:overflow encountered")
@pytest.mark.parametrize("p", [1, 2, math.inf, "l2"])
def test_projection_fast_paths_are_bit_identical_to_the_reference(p):
    rng = np.random.default_rng(0)
    for x, r in _cases(rng):
        got, want = project_lp_ball_np(x, r, p), _project_reference(x, r, 2 if p == "l2" else p)
        assert _same(got, want), (x, r)
        assert got is not x  # always a new array (LAS hands the base a view of its plan)


@pytest.mark.parametrize("bad_x, bad_r, match", [
    (np.array([[np.nan, 1.0]]), 1.0, "contains NaN"),
    (np.array([[np.inf, 1.0]]), 1.0, "contains inf"),
    (np.array([[1.0, 1.0]]), -1.0, "radius must be"),
    (np.array([[1.0, 1.0]]), np.array([-0.5]), "radius must be"),
    (np.array([[1.0, 1.0]]), np.array([np.nan]), "radius must be"),
    (np.array([[1.0, 1.0]]), np.array([np.inf]), "radius must be"),
    (np.array([[np.nan, 1.0]]), -1.0, "contains NaN"),  # the input is checked first, as before
    (np.array([[1.0, 2.0], [np.inf, 1.0]]), 1.0, "contains inf"),
    (np.array([[1.0, 1.0]]), np.array([[0.5]]), "dimensions"),  # does not broadcast to the row shape
    (np.array([[1.0, 1.0]]), np.array([0.5, 0.5]), "broadcast"),
])
@pytest.mark.parametrize("p", [1, 2, math.inf])
def test_projection_keeps_every_check(bad_x, bad_r, match, p):
    for fn in (project_lp_ball_np, _project_reference):
        with pytest.raises(ValueError, match=match):
            fn(bad_x, bad_r, p)


def _gaussian_density_grad(mean, std):
    """The Gaussian policy victim's closed-form ∇ density (robust_rl.agents.victims), so that rows stop at
    different iterations."""
    inv_var = 1.0 / (std * std)
    const = -np.log(std).sum(-1) - 0.5 * mean.shape[-1] * np.log(2 * np.pi)

    def grad(a):
        diff = a - mean
        g = -diff * inv_var
        g *= np.exp(const - 0.5 * (diff * diff * inv_var).sum(-1))[:, None]
        return g

    return grad


@pytest.mark.parametrize("m, d", [(1, 3), (1, 1), (6, 3), (0, 3), (4, 0)])
@pytest.mark.parametrize("tol", [1e-4, 0.0, 1e3])
@pytest.mark.parametrize("projected", [False, True])
def test_descent_is_bit_identical_to_the_plain_loop(m, d, tol, projected):
    rng = np.random.default_rng(m * 10 + d)
    mean, std = rng.standard_normal((m, d)), np.exp(rng.uniform(-2.0, 0.0, (m, d)))
    grad = _gaussian_density_grad(mean, std)
    project = (lambda x: mean + project_lp_ball_np(x - mean, 0.3, 2)) if projected else None
    for scale in (0.01, 0.1, 0.5, 2.0):
        start = mean + scale * rng.standard_normal((m, d))
        before = start.copy()
        for steps in (1, 3, 25):
            got = descend(None, start, steps=steps, step_size=3.0, tol=tol, project=project, grad_np=grad)
            want = _descend_reference(grad, start, steps=steps, step_size=3.0, project=project, tol=tol)
            assert _same(got[0], want[0]) and got[1] == want[1]
            assert got[0] is not start
        assert _same(start, before)  # the start is never written to


def test_descent_rows_stop_independently_as_before():
    """Rows whose updates fall below tol at different iterations (the partial-active branch)."""
    rng = np.random.default_rng(3)
    mean, std = np.zeros((5, 2)), np.exp(rng.uniform(-1.5, 0.5, (5, 2)))
    grad = _gaussian_density_grad(mean, std)
    start = rng.standard_normal((5, 2)) * np.array([[0.05], [0.3], [1.0], [3.0], [0.5]])
    got = descend(None, start, steps=25, step_size=3.0, tol=1e-3, grad_np=grad)
    want = _descend_reference(grad, start, steps=25, step_size=3.0, project=None, tol=1e-3)
    assert 1 < got[1] and _same(got[0], want[0]) and got[1] == want[1]


@pytest.mark.parametrize("temporal", ["l1", "l2"])
def test_one_episode_window_charge_is_bit_identical_to_the_batched_charge(temporal):
    """The learned attack's one-row charge (Python floats) against the vectorised charge of the same rows."""
    from gymnasium.spaces import Box

    from robust_rl.attacks.learned import WindowedProposal

    class GivenU(WindowedProposal):
        name = "given"

        def _raw(self, x, rows):
            return self.u[rows]

    rng = np.random.default_rng(5)
    space = Box(-1.0, 1.0, (3,))
    one = [GivenU(budget=0.7, horizon=5, temporal_p=temporal) for _ in range(4)]
    batched = GivenU(budget=0.7, horizon=5, temporal_p=temporal)
    for att in one:
        att.reset(1, space)
    batched.reset(4, space)
    for _ in range(23):  # several windows, spent and refreshed
        u = rng.uniform(-1, 1, (4, 3)) * rng.uniform(0, 1, (4, 1))
        obs, acts = rng.standard_normal((4, 2)), rng.uniform(-1, 1, (4, 3))
        batched.u = u
        want = batched.perturb(None, obs, acts)
        for i, att in enumerate(one):
            att.u = u[i:i + 1]
            got = att.perturb(None, obs[i:i + 1], acts[i:i + 1], rows=np.array([0]))
            assert _same(got[0], want[i]) and att.remaining[0] == batched.remaining[i]
            assert att.h[0] == batched.h[i] and att.t[0] == batched.t[i]


@pytest.mark.parametrize("m", [1, 3])
def test_descent_still_raises_on_a_non_finite_iterate(m):
    def grad(a):
        g = np.ones_like(a)
        g[0, 0] = np.nan
        return g

    for fn in (lambda s: descend(None, s, steps=5, step_size=1.0, tol=1e-4, grad_np=grad),
               lambda s: _descend_reference(grad, s, steps=5, step_size=1.0, project=None, tol=1e-4)):
        with pytest.raises(ValueError, match="non-finite"):
            fn(np.zeros((m, 3)))


def test_one_point_sphere_samples_are_bit_identical_to_the_batched_formula():
    from robust_rl.attacks.sampling import uniform_ball, uniform_sphere

    for d in (1, 3, 8):
        g1, g2 = np.random.default_rng(d), np.random.default_rng(d)
        for _ in range(50):
            got = uniform_sphere(1, d, 2, g1)
            x = g2.standard_normal((1, d))
            assert _same(got, x / np.maximum(np.sqrt((x * x).sum(-1, keepdims=True)), 1e-300))
        b1, b2 = np.random.default_rng(d), np.random.default_rng(d)
        for _ in range(50):
            got = uniform_ball(1, d, "l2", b1)
            x = b2.standard_normal((1, d))
            want = x / np.maximum(np.sqrt((x * x).sum(-1, keepdims=True)), 1e-300) * b2.random((1, 1)) ** (1.0 / d)
            assert _same(got, want)
