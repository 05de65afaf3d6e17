"""The evaluator's episode loop under public names: exact envs for a batch of episodes, and the loop over them.

``evaluate`` is ``make_envs`` + ``run_episodes`` plus the checks of its arguments. The universal fit, the
video and the training of distilled adversaries call these two directly, so their episodes are run, seeded
and recorded exactly as ``evaluate``'s are.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from robust_rl.attacks.base import Attack
from robust_rl.eval.evaluate import _make_envs, _run, episode_seeds
from robust_rl.eval.result import EvalResult

__all__ = ["episode_seeds", "make_envs", "run_episodes"]


def make_envs(env_id: str, n: int, snapshot: str = "auto", env_kwargs: dict | None = None, victim=None) -> list:
    """``n`` envs of ``env_id`` with exact snapshots (``make_env(snapshot=...)``); a victim with ``make_env``
    (``agents.victims.Victim``) adds what its folder names: env_kwargs and its observation pipeline. The caller
    closes them."""
    return _make_envs(env_id, n, snapshot, env_kwargs, victim)


def run_episodes(victim, env_id: str, attack: Attack | None, envs: Sequence, seeds: Sequence[int], *, seed: int,
                 deterministic: bool = True, max_steps: int | None = None, trace: bool = False,
                 progress: bool | Callable[[int, int], None] = False, agent_name: str | None = None) -> EvalResult:
    """One episode per entry of ``seeds`` (each env reset with it), as many at once as there are ``envs``,
    under ``attack`` (None: nominal); the ``EvalResult`` that ``evaluate`` returns. ``seed`` seeds torch's
    global RNG (stochastic nominal actions) and is recorded in the result's config."""
    return _run(victim, env_id, attack, envs, seeds, seed=seed, deterministic=deterministic,
                max_steps=max_steps, trace=trace, progress=progress, agent_name=agent_name)
