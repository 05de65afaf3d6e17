"""One virtual step of many ``MjData`` copies of gymnasium's planar walkers, without gymnasium's ``step``.

``batch_stepper(env, datas)`` returns ``step(idx, actions) -> (obs, rewards, terminated)`` for the copies
``datas[idx]`` of ``env`` (actions (n, d) in the env's action dtype), or None when ``env`` is not one of the
envs reproduced here: ``Hopper-v5``, ``Walker2d-v5`` and ``HalfCheetah-v5`` (their exact classes, any keyword
arguments, no human rendering). Per copy it does what ``MujocoEnv.do_simulation`` does (``ctrl``, ``mj_step``
with the env's ``frame_skip``, ``mj_rnePostConstraint``); rewards, terminations and observations are then
computed for all copies at once from ``qpos``/``qvel`` with the same floating-point operations, in the same
order and dtypes, as the envs' ``step``: forward reward ``w · (x_after − x_before) / dt``, healthy reward
``is_healthy · r_h``, control cost ``w_c · Σ a²`` in the action's float32 (a row sum along the last axis is the
same reduction as ``np.sum`` of that row), obs ``qpos[1:]`` and ``clip(qvel, ±10)`` (HalfCheetah: no clip).
So the results are bit-identical to ``env.unwrapped.step`` (``tests/test_rollout_fast.py`` checks it against
the env on random perturbation sequences); anything else falls back to the env's own ``step``.
"""

from __future__ import annotations

import numpy as np


def _kind(base) -> str | None:
    from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
    from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv

    if getattr(base, "render_mode", None) == "human":
        return None
    return {HopperEnv: "hopper", Walker2dEnv: "walker", HalfCheetahEnv: "cheetah"}.get(type(base))


class _Views:
    """Cached numpy views of one pool's ``MjData`` fields (building a view costs about a microsecond)."""

    def __init__(self, datas):
        self.datas = list(datas)
        self.qpos = [d.qpos for d in self.datas]
        self.qvel = [d.qvel for d in self.datas]
        self.ctrl = [d.ctrl for d in self.datas]


def views_for(datas) -> _Views:
    return _Views(datas)


def batch_stepper(env, views: _Views):
    """See the module docstring. ``views``: ``views_for(datas)`` of the pool the copies live in."""
    import mujoco

    base = env.unwrapped
    kind = _kind(base)
    if kind is None:
        return None
    model, nstep = base.model, int(base.frame_skip)
    dt = base.dt
    fw, cw = base._forward_reward_weight, base._ctrl_cost_weight
    exclude = bool(base._exclude_current_positions_from_observation)
    if kind != "cheetah":
        hr, twu = base._healthy_reward, bool(base._terminate_when_unhealthy)
        min_z, max_z = base._healthy_z_range
        min_a, max_a = base._healthy_angle_range
        if kind == "hopper":
            min_s, max_s = base._healthy_state_range
    nq, nv = model.nq, model.nv
    mj_step, rne = mujoco.mj_step, mujoco.mj_rnePostConstraint
    datas, qpos, qvel, ctrl = views.datas, views.qpos, views.qvel, views.ctrl
    first = 1 if exclude else 0

    def step(idx, actions):
        n = len(idx)
        x_before = np.empty(n)
        S = np.empty((n, nq + nv))  # per copy: qpos, qvel (the state vector)
        for c, i in enumerate(idx.tolist()):
            q, data = qpos[i], datas[i]
            x_before[c] = q[0]
            ctrl[i][:] = actions[c]
            mj_step(model, data, nstep)
            rne(model, data)
            S[c, :nq] = q
            S[c, nq:] = qvel[i]
        forward = fw * ((S[:, 0] - x_before) / dt)
        ctrl_cost = cw * np.square(actions).sum(axis=1)  # float32 rows (C order): np.sum of each row
        obs = S[:, first:].copy()
        if kind == "cheetah":
            return obs, forward - ctrl_cost, np.zeros(n, dtype=bool)
        vel = obs[:, nq - first:]
        np.clip(vel, -10, 10, out=vel)
        z, angle = S[:, 1], S[:, 2]
        healthy = (min_z < z) & (z < max_z) & (min_a < angle) & (angle < max_a)
        if kind == "hopper":
            state = S[:, 2:]
            healthy &= ((min_s < state) & (state < max_s)).all(axis=1)
        rewards = (forward + healthy * hr) - ctrl_cost
        return obs, rewards, ~healthy & twu if twu else np.zeros(n, dtype=bool)

    return step
