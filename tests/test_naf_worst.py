"""The exact worst case of NAF's quadratic critic over an l2 ball, against brute force on the sphere."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from robust_rl.algos.naf_worst import worst_case_delta, worst_case_q


def _sphere(d: int, n: int) -> np.ndarray:
    if d == 2:
        ang = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return np.stack([np.cos(ang), np.sin(ang)], -1)
    i = np.arange(n) + 0.5  # Fibonacci sphere
    phi = np.arccos(1 - 2 * i / n)
    theta = math.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], -1)


def _quad(x, P, delta):
    w = x + delta
    return np.einsum("...i,ij,...j->...", w, P, w)


@pytest.mark.parametrize("d", [2, 3])
def test_maximiser_beats_dense_sphere_search(d):
    rng = np.random.default_rng(d)
    n_rows = 40
    A = rng.normal(size=(n_rows, d, d))
    P = A @ A.transpose(0, 2, 1) + 0.05 * np.eye(d)
    x = rng.normal(size=(n_rows, d)) * rng.choice([0.01, 0.3, 2.0], size=(n_rows, 1))
    eps = rng.choice([0.05, 0.5, 3.0], size=n_rows)
    delta = worst_case_delta(th.tensor(x), th.tensor(P), th.tensor(eps)).numpy()
    assert np.allclose(np.linalg.norm(delta, axis=-1), eps, rtol=1e-9)  # on the sphere: the max of a convex f
    dirs = _sphere(d, 200_000 if d == 3 else 100_000)
    for k in range(n_rows):
        brute = _quad(x[k], P[k], eps[k] * dirs).max()
        exact = _quad(x[k], P[k], delta[k])
        assert exact >= brute - 1e-9 * max(1.0, brute)  # never worse than any sampled point
        assert exact <= brute * (1 + 1e-3) + 1e-9  # and the dense search gets close to it (sanity)


def test_hard_case_goes_along_the_top_eigenvector():
    # x has no component on P's top eigenvector e2; for a large ball the optimum still uses e2.
    P = th.tensor([[[1.0, 0.0], [0.0, 3.0]]], dtype=th.float64)
    x = th.tensor([[0.1, 0.0]], dtype=th.float64)
    eps = 2.0
    delta = worst_case_delta(x, P, eps)[0].numpy()
    # Closed form for the hard case: z1 = lam1*y1/(lam_max - lam1) = 0.05, the rest along e2.
    assert delta[0] == pytest.approx(0.05, abs=1e-9)
    assert abs(delta[1]) == pytest.approx(math.sqrt(eps**2 - 0.05**2), abs=1e-9)
    brute = _quad(x[0].numpy(), P[0].numpy(), eps * _sphere(2, 400_000)).max()
    assert _quad(x[0].numpy(), P[0].numpy(), delta) >= brute - 1e-9


def test_zero_radius_and_errors():
    P = th.eye(2, dtype=th.float64).expand(3, 2, 2)
    x = th.randn(3, 2, dtype=th.float64)
    assert th.equal(worst_case_delta(x, P, 0.0), th.zeros(3, 2, dtype=th.float64))
    with pytest.raises(ValueError, match="eps must be >= 0"):
        worst_case_delta(x, P, -1.0)
    with pytest.raises(ValueError, match="non-finite"):
        worst_case_delta(x * float("nan"), P, 1.0)


def test_worst_case_q_is_the_minimum_and_its_gradient_is_the_envelope():
    th.manual_seed(0)
    value = th.randn(5, dtype=th.float64, requires_grad=True)
    mu = th.randn(5, 3, dtype=th.float64, requires_grad=True)
    L = th.randn(5, 3, 3, dtype=th.float64).tril()
    P = (L @ L.transpose(-1, -2) + 0.1 * th.eye(3, dtype=th.float64)).requires_grad_(True)
    a = th.randn(5, 3, dtype=th.float64)
    q = worst_case_q(value, mu, P, a, 0.4)
    dirs = th.tensor(_sphere(3, 100_000))
    for k in range(5):
        w = a[k] - mu[k].detach() + 0.4 * dirs
        brute = (value[k].detach() - 0.5 * th.einsum("ni,ij,nj->n", w, P[k].detach(), w)).min()
        assert float(q[k].detach()) <= float(brute) + 1e-9
    q.sum().backward()  # envelope theorem: dq/dV = 1
    assert th.allclose(value.grad, th.ones(5, dtype=th.float64))


def test_naf_td_target_mixes_in_the_brute_force_worst_case():
    import gymnasium as gym

    from robust_rl.algos.naf import NAF

    env = gym.make("LunarLanderContinuous-v3")
    kw = dict(policy_kwargs={"net_arch": [16]}, learning_starts=0, seed=0, gamma=0.9)
    plain = NAF("MlpPolicy", env, **kw)
    robust = NAF("MlpPolicy", env, robust_eps=0.3, robust_weight=0.25, **kw)
    robust.policy.load_state_dict(plain.policy.state_dict())
    th.manual_seed(1)
    obs = th.randn(6, env.observation_space.shape[0])
    rewards, dones = th.randn(6), th.tensor([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    y_plain = plain._td_target(obs, rewards, dones)
    y_robust = robust._td_target(obs, rewards, dones)
    with th.no_grad():
        mu = plain.policy.naf_net(obs)[1]
        dirs = th.tensor(_sphere(2, 100_000), dtype=th.float32)
        for k in range(6):
            cand = mu[k] + 0.3 * dirs
            q = plain.policy.q_value(obs[k].expand(len(cand), -1), cand, target=True)
            q_nom = plain.policy.q_value(obs[k : k + 1], mu[k : k + 1], target=True)[0]
            expect = rewards[k] + 0.9 * (1 - dones[k]) * (0.75 * q_nom + 0.25 * q.min())
            assert float(y_robust[k]) == pytest.approx(float(expect), abs=2e-4)
            assert float(y_plain[k]) == pytest.approx(float(rewards[k] + 0.9 * (1 - dones[k]) * q_nom), abs=1e-5)
    assert (y_robust <= y_plain + 1e-6).all()
    with pytest.raises(ValueError, match="robust_weight must be in"):
        NAF("MlpPolicy", env, robust_weight=1.5, **kw)
    with pytest.raises(ValueError, match="robust_eps must be"):
        NAF("MlpPolicy", env, robust_eps=-0.1, **kw)


def test_float32_inputs_give_finite_float32_maximisers():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(64, 2, 2)).astype(np.float32) * 50
    P = th.tensor(A @ A.transpose(0, 2, 1))
    x = th.tensor(rng.normal(size=(64, 2)).astype(np.float32))
    x[:8] = 0.0  # exactly at the mean: every point of the sphere is optimal
    delta = worst_case_delta(x, P, 0.45)
    assert delta.dtype == th.float32 and th.isfinite(delta).all()
    assert th.allclose(delta.norm(dim=-1), th.full((64,), 0.45), atol=1e-6)
