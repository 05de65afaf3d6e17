"""Seeded sampling on ℓp spheres and balls (shapes ``(n, d)``; ``generator`` is a ``torch.Generator``)."""

from __future__ import annotations

import math

import torch

from robust_rl.attacks.projections import norm_order


def uniform_sphere(n: int, d: int, p, generator: torch.Generator, dtype=torch.float64) -> torch.Tensor:
    """Points uniform (w.r.t. surface measure) on the unit ℓp sphere, p in {1, 2, inf}."""
    order = norm_order(p)
    if order == 2.0:
        x = torch.randn(n, d, generator=generator, dtype=dtype)
        return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-300)
    if order == 1.0:
        # |x_i| ~ Dirichlet(1, …, 1) (normalised exponentials) with random signs: uniform on the ℓ1 sphere.
        e = -torch.log(torch.rand(n, d, generator=generator, dtype=dtype).clamp_min(1e-300))
        signs = torch.randint(0, 2, (n, d), generator=generator).to(dtype) * 2 - 1
        return signs * e / e.sum(-1, keepdim=True)
    # ℓ∞: pick one of the 2d faces uniformly (all have equal area), uniform on that face.
    x = torch.rand(n, d, generator=generator, dtype=dtype) * 2 - 1
    face = torch.randint(0, d, (n,), generator=generator)
    sign = torch.randint(0, 2, (n,), generator=generator).to(dtype) * 2 - 1
    x[torch.arange(n), face] = sign
    return x


def uniform_ball(n: int, d: int, p, generator: torch.Generator, dtype=torch.float64) -> torch.Tensor:
    """Points uniform in volume in the unit ℓp ball (radius ~ U^{1/d} times a uniform sphere point;
    exact for every p because the ℓp ball is star-shaped and its cone measure is the surface's)."""
    order = norm_order(p)
    if order == math.inf:
        return torch.rand(n, d, generator=generator, dtype=dtype) * 2 - 1
    if order == 1.0:
        e = -torch.log(torch.rand(n, d + 1, generator=generator, dtype=dtype).clamp_min(1e-300))
        signs = torch.randint(0, 2, (n, d), generator=generator).to(dtype) * 2 - 1
        return signs * e[:, :d] / e.sum(-1, keepdim=True)
    radius = torch.rand(n, 1, generator=generator, dtype=dtype) ** (1.0 / d)
    return uniform_sphere(n, d, p, generator, dtype) * radius
