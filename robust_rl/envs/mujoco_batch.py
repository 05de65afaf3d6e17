"""One virtual step of many ``MjData`` copies of gymnasium's planar walkers, without gymnasium's ``step``.

``batch_stepper(env, views)`` returns ``step(idx, actions) -> (obs, rewards, terminated)`` for the copies
``datas[idx]`` of ``env`` (``views = views_for(datas)``; actions (n, d) in the env's action dtype), or None when
``env`` is not one of the envs reproduced here: ``Hopper-v5``, ``Walker2d-v5`` and ``HalfCheetah-v5`` (their
exact classes, any keyword arguments, no human rendering). Per copy it does what ``MujocoEnv.do_simulation``
does (``ctrl``, ``mj_step`` with the env's ``frame_skip``, ``mj_rnePostConstraint``); rewards, terminations and
observations are then computed for all copies at once from ``qpos``/``qvel`` with the same floating-point
operations, in the same order and dtypes, as the envs' ``step``: forward reward ``w · (x_after − x_before) /
dt``, healthy reward ``is_healthy · r_h``, control cost ``w_c · Σ a²`` in the action's float32 (a row sum along
the last axis is the same reduction as ``np.sum`` of that row), obs ``qpos[1:]`` and ``clip(qvel, ±10)``
(HalfCheetah: no clip). The unwrapped envs' ``truncated`` is always False (the ``TimeLimit`` wrapper truncates)
and their ``info`` is not reproduced. So the results are bit-identical to ``env.unwrapped.step``;
``tests/test_fast_paths.py`` checks it against the installed gymnasium's own ``step`` on seeded random states
and actions.

The guard: the gymnasium code mirrored here (each env's ``step``, ``_get_obs``, ``_get_rew``, ``control_cost``,
``is_healthy``, ``healthy_reward`` and ``MujocoEnv``'s ``do_simulation``, ``_step_mujoco_simulation``,
``state_vector`` and ``dt``, as the env's class resolves them) is fingerprinted (sha256 of the source text) at
first use and compared with ``MIRRORED_SOURCE``, the fingerprints of the gymnasium release this module was
checked against. Any difference, or source that cannot be read, makes ``batch_stepper`` warn once and return
None, so the env's own ``step`` runs: slower, never different. A fingerprint and not a trial of a few steps:
it is the same decision on every machine and run, covers branches that a few random steps may never reach
(unhealthy states, clipped velocities), and costs nothing per use; what it does not cover (numpy's and
MuJoCo's arithmetic) is what the equivalence tests exercise on the installed versions.
"""

from __future__ import annotations

import hashlib
import inspect
import warnings

import numpy as np

GYMNASIUM_CHECKED = "1.4.0"
"""The gymnasium release whose source ``MIRRORED_SOURCE`` fingerprints (and the tests compared against)."""
MIRRORED_SOURCE = {
    "hopper": "08cb7681296cdc3160322bc077ff288926f79c2bd0dca8acc3e94c3e2c680e42",
    "walker": "58a2411711327898671e2e79e3f9e40b5ca26b06ed038a6abb5b8fdc85689ea6",
    "cheetah": "bd621a4d2191e77eaef076a000b1fee88178e50dff4f7d52868b5cb6ce166d96",
}
"""sha256 of the mirrored gymnasium source per env kind (``mirrored_source_sha256``)."""
_METHODS = {
    "hopper": ("step", "_get_obs", "_get_rew", "control_cost", "is_healthy", "healthy_reward"),
    "walker": ("step", "_get_obs", "_get_rew", "control_cost", "is_healthy", "healthy_reward"),
    "cheetah": ("step", "_get_obs", "_get_rew", "control_cost"),
}
_SIMULATION = ("do_simulation", "_step_mujoco_simulation", "state_vector", "dt")
_VERIFIED: dict = {}  # kind -> whether the installed gymnasium's source is the mirrored one (checked once)


def mirrored_source_sha256(cls, kind: str) -> str:
    """sha256 of the source of the methods of ``cls`` (an env class) that ``batch_stepper`` mirrors for ``kind``,
    as ``cls`` resolves them (an override anywhere in its MRO is included). OSError/TypeError when the source
    cannot be read."""
    h = hashlib.sha256()
    for name in (*_METHODS[kind], *_SIMULATION):
        member = inspect.getattr_static(cls, name)
        fn = member.fget if isinstance(member, property) else member
        h.update(f"{name}\n{inspect.getsource(fn)}\n".encode())
    return h.hexdigest()


def _verified(cls, kind: str) -> bool:
    ok = _VERIFIED.get(kind)
    if ok is None:
        try:
            found = mirrored_source_sha256(cls, kind)
        except (OSError, TypeError) as exc:  # no source to read: nothing to compare
            found, why = None, f"its source cannot be read ({exc})"
        else:
            why = f"its source differs from gymnasium {GYMNASIUM_CHECKED}'s (sha256 {found[:12]}…)"
        ok = _VERIFIED[kind] = found == MIRRORED_SOURCE[kind]
        if not ok:
            import gymnasium

            warnings.warn(f"robust_rl.envs.mujoco_batch: {cls.__name__} of the installed gymnasium "
                          f"{gymnasium.__version__} is not the code the batched step mirrors: {why}; its own step "
                          "is used instead (the same numbers, slower)", RuntimeWarning, stacklevel=3)
    return ok


def _kind(base) -> str | None:
    from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
    from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv

    if getattr(base, "render_mode", None) == "human":
        return None
    kind = {HopperEnv: "hopper", Walker2dEnv: "walker", HalfCheetahEnv: "cheetah"}.get(type(base))
    return kind if kind is not None and _verified(type(base), kind) else None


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
