"""Projections: exact optimality certificates, closed forms, brute force, edge cases."""

import itertools
import math

import numpy as np
import pytest
import torch

from robust_rl.attacks.projections import (
    dual_order,
    lp_norm,
    mixed_norm,
    norm_order,
    project_lp_ball,
    project_mixed_ball,
)

P_VALUES = [1, 2, math.inf]


def _random_points(n_rows=256, dim=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    scale = torch.exp(torch.randn(n_rows, 1, generator=g, dtype=torch.float64))
    return torch.randn(n_rows, dim, generator=g, dtype=torch.float64) * scale


def _certificate_gap(x, y, r, p):
    """Euclidean projection optimality: y = P_C(x) iff y ∈ C and max_{z∈C} <x−y, z−y> ≤ 0.
    For C = {‖z‖_p ≤ r}: max_z <g, z> = r‖g‖_q (q dual), so the gap r‖g‖_q − <g, y> must be ≤ 0."""
    g = x - y
    return r * torch.linalg.vector_norm(g, ord=dual_order(p), dim=-1) - (g * y).sum(-1)


@pytest.mark.parametrize("p", P_VALUES)
def test_projection_is_exact_by_optimality_certificate(p):
    x = _random_points()
    r = 1.3
    y = project_lp_ball(x, r, p)
    assert (lp_norm(y, p) <= r * (1 + 1e-12)).all()
    gap = _certificate_gap(x, y, r, p)
    assert (gap <= 1e-9 * (1 + x.abs().sum(-1))).all(), gap.max()


def test_l1_projection_matches_brute_force_over_faces():
    # Brute force for small n: the projection onto the ℓ1 ball of a point outside lies on a face
    # {sign pattern s, support S}: minimise ‖y − x‖² s.t. Σ_S s_i y_i = r, y_i s_i ≥ 0, y_{not S} = 0.
    x = _random_points(n_rows=64, dim=3, seed=1) * 3
    r = 1.0
    y = project_lp_ball(x, r, 1)
    for row in range(x.shape[0]):
        xi = x[row]
        if xi.abs().sum() <= r:
            assert torch.equal(y[row], xi)
            continue
        best, best_d = None, math.inf
        for support in itertools.chain.from_iterable(itertools.combinations(range(3), k) for k in (1, 2, 3)):
            s = torch.sign(xi)
            idx = list(support)
            # Projection onto the hyperplane Σ_S s_i y_i = r within the support.
            shift = ((s[idx] * xi[idx]).sum() - r) / len(idx)
            cand = torch.zeros(3, dtype=xi.dtype)
            cand[idx] = xi[idx] - shift * s[idx]
            if ((cand[idx] * s[idx]) < -1e-12).any():
                continue
            d = float(((cand - xi) ** 2).sum())
            if d < best_d:
                best, best_d = cand, d
        assert torch.allclose(y[row], best, atol=1e-10), (xi, y[row], best)


@pytest.mark.parametrize("p", P_VALUES)
def test_points_inside_are_untouched_bit_for_bit(p):
    x = _random_points() * 1e-3
    y = project_lp_ball(x, 10.0, p)
    assert torch.equal(x, y)


@pytest.mark.parametrize("p", P_VALUES)
def test_idempotent(p):
    y = project_lp_ball(_random_points(), 0.7, p)
    assert torch.allclose(project_lp_ball(y, 0.7, p), y, atol=1e-12)


@pytest.mark.parametrize("p", P_VALUES)
def test_radius_zero_gives_zeros_and_zero_vector_stays(p):
    x = _random_points(8)
    assert torch.equal(project_lp_ball(x, 0.0, p), torch.zeros_like(x))
    z = torch.zeros(4, 3, dtype=torch.float64)
    assert torch.equal(project_lp_ball(z, 1.0, p), z)
    assert torch.equal(project_lp_ball(z, 0.0, p), z)


def test_l2_closed_form_and_batched_radius():
    x = torch.tensor([[3.0, 4.0], [0.3, 0.4], [6.0, 8.0]], dtype=torch.float64)
    r = torch.tensor([1.0, 1.0, 5.0], dtype=torch.float64)
    y = project_lp_ball(x, r, 2)
    expected = torch.tensor([[0.6, 0.8], [0.3, 0.4], [3.0, 4.0]], dtype=torch.float64)
    assert torch.allclose(y, expected, atol=1e-15)


def test_leading_batch_dims_are_preserved():
    x = torch.randn(2, 3, 4, 5, dtype=torch.float64)
    y = project_lp_ball(x, 0.5, 1)
    assert y.shape == x.shape
    flat = project_lp_ball(x.reshape(-1, 5), 0.5, 1).reshape(x.shape)
    assert torch.equal(y, flat)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nan_and_inf_raise(bad):
    x = torch.tensor([[1.0, bad]])
    with pytest.raises(ValueError, match="NaN|inf"):
        project_lp_ball(x, 1.0, 2)
    with pytest.raises(ValueError, match="NaN|inf"):
        project_mixed_ball(x.unsqueeze(0), 1.0, 2, 2)


def test_bad_norm_and_negative_radius_raise():
    with pytest.raises(ValueError, match="unsupported norm"):
        project_lp_ball(torch.ones(1, 2), 1.0, 3)
    with pytest.raises(ValueError, match="radius must be >= 0"):
        project_lp_ball(torch.ones(1, 2), -1.0, 2)
    assert norm_order("l2") == 2.0 and norm_order("linf") == math.inf


# ----------------------------------------------------------------------------------------- mixed ball
def _mixed_points(n=128, H=5, d=3, seed=2):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, H, d, generator=g, dtype=torch.float64) * torch.exp(
        torch.randn(n, H, 1, generator=g, dtype=torch.float64))


def test_mixed_l2_l2_equals_frobenius_projection():
    X = _mixed_points()
    r = 2.0
    Y = project_mixed_ball(X, r, 2, 2)
    flat = project_lp_ball(X.reshape(X.shape[0], -1), r, 2).reshape(X.shape)
    assert torch.allclose(Y, flat, atol=1e-12)


def test_mixed_l2_l1_is_exact_group_lasso_projection():
    # C = {Σ_k ‖δ_k‖₂ ≤ r}; its dual norm is max_k ‖g_k‖₂, so the certificate is r·max_k‖g_k‖₂ − <g, Y> ≤ 0.
    X = _mixed_points()
    r = 1.5
    Y = project_mixed_ball(X, r, 2, 1)
    assert (mixed_norm(Y, 2, 1) <= r * (1 + 1e-12)).all()
    G = X - Y
    gap = r * lp_norm(G, 2).amax(-1) - (G * Y).sum((-1, -2))
    assert (gap <= 1e-9 * (1 + X.abs().sum((-1, -2)))).all(), gap.max()


@pytest.mark.parametrize("ps,pt", [(1, 1), (1, 2), (2, 1), (2, 2), (math.inf, 2)])
def test_mixed_projection_is_feasible_idempotent_and_keeps_inside_points(ps, pt):
    X = _mixed_points()
    r = torch.linspace(0.0, 3.0, X.shape[0], dtype=torch.float64)
    Y = project_mixed_ball(X, r, ps, pt)
    assert (mixed_norm(Y, ps, pt) <= r * (1 + 1e-12) + 1e-15).all()
    assert torch.allclose(project_mixed_ball(Y, r, ps, pt), Y, atol=1e-12)
    small = X * 1e-4
    assert torch.equal(project_mixed_ball(small, 100.0, ps, pt), small)
    assert torch.equal(project_mixed_ball(X, 0.0, ps, pt), torch.zeros_like(X))


@pytest.mark.parametrize("p", P_VALUES)
def test_numpy_twins_are_bit_identical(p):
    from robust_rl.attacks.projections import project_lp_ball_np, project_mixed_ball_np

    x = _random_points(400, 4, seed=7)
    r = torch.linspace(0.0, 3.0, 400, dtype=torch.float64)
    # Same algorithm; the ℓ2 norm's summation order may differ in the last bit between numpy and torch.
    assert np.allclose(project_lp_ball_np(x.numpy(), r.numpy(), p), project_lp_ball(x, r, p).numpy(),
                       rtol=1e-14, atol=0)
    X = _mixed_points(64, 5, 3, seed=8)
    R = torch.linspace(0.0, 4.0, 64, dtype=torch.float64)
    for pt in (1, 2):
        assert np.allclose(project_mixed_ball_np(X.numpy(), R.numpy(), p, pt),
                           project_mixed_ball(X, R, p, pt).numpy(), rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="NaN"):
        project_lp_ball_np(np.array([[np.nan, 1.0]]), 1.0, p)


# ------------------------------------------------------------ mixed ball against an independent solver
def _ball_by_bisection(x, r, p):
    """Projection of the vector x onto {‖y‖_p ≤ r} without the library's algorithm: p = 2 rescales, p = ∞
    clips, p = 1 finds the soft threshold θ with Σ max(|x_i| − θ, 0) = r by 200 bisection steps."""
    x = np.asarray(x, dtype=np.float64)
    if np.linalg.norm(x, ord=p) <= r:
        return x.copy()
    if p == 2:
        return x * (r / np.linalg.norm(x))
    if p == math.inf:
        return np.clip(x, -r, r)
    lo, hi = 0.0, np.abs(x).max()
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.maximum(np.abs(x) - mid, 0).sum() > r else (lo, mid)
    return np.sign(x) * np.maximum(np.abs(x) - hi, 0)


def _mixed_cases(n=40, H=4, d=3, seed=11):
    g = np.random.default_rng(seed)
    return g.normal(size=(n, H, d)) * np.exp(g.normal(size=(n, H, 1))), g.uniform(0.3, 2.0, size=n)


@pytest.mark.parametrize("pt", [1, 2])
@pytest.mark.parametrize("ps", [1, 2, math.inf])
def test_mixed_projection_equals_an_independent_solver(ps, pt):
    """Whole outputs, not norms. The two-step rule (docs/attacks.md) equals its steps solved independently
    (v = the ℓ_{pt} projection of the row norms n, then row k onto its ℓ_{ps} ball of radius v_k), in both the
    torch and the numpy (LAS's) implementation. Whether that is the Euclidean projection onto the mixed ball
    is decided by its optimality certificate (the mixed norm's dual is ‖·‖_{ps*, pt*}): for ps = 2 it is,
    at every point; for ps = 1, ∞ (the paper's heuristic) it is not, at some points."""
    from robust_rl.attacks.projections import project_mixed_ball_np

    X, R = _mixed_cases()
    Y_np = project_mixed_ball_np(X, R, ps, pt)
    Y_torch = project_mixed_ball(torch.as_tensor(X), torch.as_tensor(R), ps, pt).numpy()
    qs, qt = dual_order(ps), dual_order(pt)
    gaps = []
    for x, r, y_np, y_t in zip(X, R, Y_np, Y_torch):
        v = _ball_by_bisection(np.linalg.norm(x, ord=ps, axis=-1), r, pt)
        steps = np.stack([_ball_by_bisection(x[k], v[k], ps) for k in range(len(x))])
        assert np.allclose(y_np, steps, rtol=0, atol=1e-12), (x, r, y_np, steps)
        assert np.allclose(y_t, steps, rtol=0, atol=1e-12)
        g = x - y_np
        gaps.append((r * np.linalg.norm(np.linalg.norm(g, ord=qs, axis=-1), ord=qt) - (g * y_np).sum())
                    / (1 + np.abs(x).sum()))
    gaps = np.array(gaps)
    if ps == 2:
        assert (gaps <= 1e-9).all(), gaps.max()
    else:
        assert (gaps > 1e-3).any()  # a heuristic: a solver's exact projection would fail this line
