"""Seeded sampling on ℓp spheres and balls: ``(n, d)`` float64 arrays from a ``numpy.random.Generator``."""

from __future__ import annotations

import math

import numpy as np

from robust_rl.attacks.projections import _sum, norm_order


def uniform_sphere(n: int, d: int, p, rng: np.random.Generator) -> np.ndarray:
    """Points uniform (w.r.t. surface measure) on the unit ℓp sphere, p in {1, 2, inf}."""
    order = norm_order(p)
    if order == 2.0:
        x = rng.standard_normal((n, d))
        if n == 1 and d:  # one point (a single episode's step): the same IEEE ops on a Python float
            return x / max(math.sqrt(_sum(x * x, axis=-1).item()), 1e-300)
        return x / np.maximum(np.sqrt(_sum(x * x, axis=-1, keepdims=True)), 1e-300)
    if order == 1.0:
        # |x_i| ~ Dirichlet(1, …, 1) (normalised exponentials) with random signs: uniform on the ℓ1 sphere.
        e = rng.standard_exponential((n, d))
        signs = rng.integers(0, 2, (n, d)) * 2.0 - 1.0
        return signs * e / e.sum(-1, keepdims=True)
    # ℓ∞: pick one of the 2d faces uniformly (all have equal area), uniform on that face.
    x = rng.uniform(-1.0, 1.0, (n, d))
    face = rng.integers(0, d, n)
    x[np.arange(n), face] = rng.integers(0, 2, n) * 2.0 - 1.0
    return x


def uniform_ball(n: int, d: int, p, rng: np.random.Generator) -> np.ndarray:
    """Points uniform in volume in the unit ℓp ball (radius ~ U^{1/d} times a uniform sphere point; exact for
    every p because the ℓp ball is star-shaped and its cone measure is the surface's)."""
    order = norm_order(p)
    if order == math.inf:
        return rng.uniform(-1.0, 1.0, (n, d))
    if order == 1.0:
        e = rng.standard_exponential((n, d + 1))
        signs = rng.integers(0, 2, (n, d)) * 2.0 - 1.0
        return signs * e[:, :d] / e.sum(-1, keepdims=True)
    return uniform_sphere(n, d, p, rng) * rng.random((n, 1)) ** (1.0 / d)
