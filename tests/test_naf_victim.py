"""The NAF ("DDQN") victim: Q surrogate, closed-form gradient, and MAS against the quadratic's exact optimum."""

import numpy as np
import torch

from robust_rl.agents import NAFVictim, guess_algo, load_agent
from robust_rl.attacks import MAS


def test_naf_victim_loads_and_its_gradient_is_exact(tiny_models):
    path = tiny_models("ddqn", "LunarLanderContinuous-v3")
    assert guess_algo(path) == "ddqn"
    victim = load_agent(path)
    assert isinstance(victim, NAFVictim)
    obs = np.random.default_rng(0).normal(size=(6, 8))
    a = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, size=(6, 2)))
    x = a.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad(victim.surrogate(obs, x).sum(), x)
    assert np.allclose(victim.grad_fn(obs)(a.numpy()), auto.numpy(), rtol=1e-9, atol=1e-12)
    # The surrogate is the policy's own Q (scaled units inside).
    q = victim.policy.q_value(victim.obs_tensor(obs), victim.scale(a).float()).double()
    assert torch.allclose(victim.surrogate(obs, a), q, atol=1e-5)
    # Greedy action = argmax of Q = μ.
    assert np.allclose(victim.act(obs), victim.quadratic_terms(obs)[1].numpy(), atol=1e-6)


def test_mas_finds_the_closed_form_minimiser_of_the_naf_quadratic(tiny_models):
    # At a = μ(s), min_{‖δ‖₂ ≤ b} Q(s, μ + δ) = V − ½ b² λ_max(P) (P in env units): a known answer per state.
    victim = load_agent(tiny_models("ddqn", "LunarLanderContinuous-v3"))
    obs = np.random.default_rng(2).normal(size=(8, 8))
    value, mu, P = (t.numpy() for t in victim.quadratic_terms(obs))
    b = 0.2
    attack = MAS(budget=b, steps=3000, step_size=0.2 / np.linalg.eigvalsh(P).max(), tol=0.0,
                 project_each_step=True, seed=0)
    attack.reset(8, victim.action_space)
    actions = victim.act(obs)
    delta = attack.perturb(victim, obs, actions)
    got = victim.surrogate(obs, torch.as_tensor(actions + delta)).numpy()
    expected = value - 0.5 * b * b * np.linalg.eigvalsh(P).max(-1)
    inside = (np.abs(mu) + b < 1).all(-1)  # the closed form ignores the box; compare where it does not bind
    assert inside.sum() >= 4
    assert np.allclose(got[inside], expected[inside], rtol=1e-4, atol=1e-6)
