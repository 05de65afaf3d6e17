"""Closed-loop virtual rollouts of many perturbation sequences from the current states of a batch of envs.

``closed_loop(envs, rows, deltas, lengths, policy, gamma=...)`` runs, for every row i and candidate j, an exact
copy of ``envs[rows[i]]`` for up to ``lengths[i]`` steps with the action ``clip(policy(s) + deltas[i, j, k])``:
the victim reacts to the states the perturbed actions produce. ``policy`` maps a batch of raw observations
(N, obs_dim) to actions in env units (N, d); it is called **once per virtual step for all copies of all
rows**. Returns ``Rollout``: the discounted return Σ_k γ^k r_k of each copy, whether it is still alive (not
terminated) after its last step, its last observation and the number of steps it ran.

Simulators, per env family:

- MuJoCo (the env's own exact layer, or a memory agent's ``PrevActionEnv`` right above it): the copies are pooled
  ``MjData`` objects of one spare simulator, restored from each row's exact
  snapshot (``mujoco_state.restore_mujoco``) and stepped in-process; no IPC. Hopper, Walker2d and HalfCheetah
  (v5) step through ``mujoco_batch`` (``mj_step`` per copy, rewards/terminations/observations for all copies at
  once, bit-identical to the env's ``step``); other envs by swapping each copy into the spare env's ``step``.
- Anything else (env servers, replay): one exact ``fork`` per copy, stepped concurrently (one round trip
  per virtual step; ``remote`` envs run the whole rollout inside the server instead when the policy has a
  ``spec``, see ``RemoteEnv.rr_rollout_async``).

The episode's time limit caps every rollout (no rewards beyond truncation). This module never imports torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robust_rl.envs.mujoco_batch import batch_stepper, views_for
from robust_rl.envs.mujoco_state import MujocoExactEnv, restore_mujoco
from robust_rl.envs.snapshot import exact_layer

FAST_MUJOCO = True
"""Step MuJoCo copies with ``mujoco_batch`` where it reproduces the env (False: always through the env's own
``step``, the reference path that tests and benchmarks compare against)."""


@dataclass
class Rollout:
    returns: np.ndarray  # (m, K) discounted returns
    alive: np.ndarray  # (m, K) not terminated after the last step
    final_obs: np.ndarray  # (m, K, *obs_shape)
    steps: np.ndarray  # (m, K) steps run


def steps_left(env) -> int | None:
    """Steps until the env's time limit truncates the running episode (None: no limit)."""
    spec = getattr(env, "spec", None)
    limit = getattr(spec, "max_episode_steps", None)
    if limit is None:
        return None
    layer = exact_layer(env)
    while not hasattr(layer, "elapsed_steps") and getattr(layer, "env", None) is not None:
        layer = layer.env  # a wrapper layer (a memory agent's previous action) above the layer that counts
    return max(0, int(limit) - int(getattr(layer, "elapsed_steps", 0)))


def closed_loop(envs, rows, deltas, lengths, policy: Callable[[np.ndarray], np.ndarray], *, gamma: float = 1.0,
                obs=None, mix=None) -> Rollout:
    """See the module docstring. ``deltas`` (m, K, L, d); ``lengths`` (m,) <= L; ``obs`` (m, *obs_shape): the
    rows' current observations (the first policy input; avoids one query of the env). ``mix``: (weights (m, K, L),
    targets (m, K, L, d)) or None: step k of copy (i, j) executes clip((1 − w)·clip(policy(s) + δ) + w·target)
    with w = weights[i, j, k] (w = 0: the perturbed action itself; 1: the target, a takeover's ā)."""
    deltas = np.asarray(deltas, dtype=np.float64)
    rows = np.asarray(rows, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64).copy()
    for i, r in enumerate(rows):
        left = steps_left(envs[int(r)])
        if left is not None:
            lengths[i] = min(lengths[i], left)
    layers = [exact_layer(envs[int(r)]) for r in rows]
    # the pooled-MjData path reads and writes the simulator itself, so only where the exact layer is the MuJoCo
    # env's own: a wrapper layer above it (a memory agent's previous action, a time feature or frame stack)
    # changes the observations, and its copies are stepped as forks of that layer
    if all(isinstance(layer, MujocoExactEnv) for layer in layers):
        return _mujoco(layers, deltas, lengths, policy, gamma, obs, mix=mix)
    # a memory agent's env: the previous executed action appended to the MuJoCo env's observation, which the
    # pooled path reproduces by appending the clipped action it steps with
    if obs is not None and all(getattr(type(layer), "appends_action", False) for layer in layers):
        inner = [exact_layer(layer.env) for layer in layers]
        if all(isinstance(layer, MujocoExactEnv) for layer in inner):
            return _mujoco(inner, deltas, lengths, policy, gamma, obs, memory=layers[0], mix=mix)
    # Many candidates: forked servers beat replaying the episode once per copy, so hybrid envs move over now.
    if mix is None and obs is not None and hasattr(policy, "spec") and \
            all(hasattr(layer, "rr_rollout_async") for layer in layers):
        return _in_server(layers, deltas, lengths, policy, gamma, obs)
    return _forks(layers, deltas, lengths, policy, gamma, obs, mix=mix)


def runs_in_server(layer) -> bool:
    """Whether ``layer`` lives in an env server that can run rollouts itself (``RemoteEnv.rr_rollout_async``)."""
    return hasattr(layer, "rr_rollout_async") and layer.rr_can_rollout()


def _loop(m, K, deltas, lengths, policy, gamma, obs0, step_all, low, high, mix=None) -> Rollout:
    """The shared closed loop: ``step_all(live_flat_index, actions) -> (obs, rewards, terminated)``."""
    L = deltas.shape[2]
    n = m * K
    if mix is not None:
        weights = np.asarray(mix[0], dtype=np.float64).reshape(n, L)
        targets = np.asarray(mix[1], dtype=np.float64).reshape(n, L, -1)
    flat_obs = np.repeat(np.asarray(obs0, dtype=np.float64), K, axis=0)
    returns = np.zeros(n)
    alive = np.ones(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    length = np.repeat(lengths, K)
    flat_deltas = deltas.reshape(n, L, -1)
    discount = 1.0
    for k in range(L):
        live = np.nonzero(alive & (length > k))[0]
        if live.size == 0:
            break
        actions = np.clip(policy(flat_obs[live]) + flat_deltas[live, k], low, high)
        if mix is not None:
            w = weights[live, k][:, None]
            actions = np.clip((1.0 - w) * actions + w * targets[live, k], low, high)
        o, r, term = step_all(live, actions)
        flat_obs[live] = o
        returns[live] += discount * r
        steps[live] += 1
        alive[live[term]] = False
        discount *= gamma
    shape = flat_obs.shape[1:]
    return Rollout(returns.reshape(m, K), alive.reshape(m, K), flat_obs.reshape(m, K, *shape), steps.reshape(m, K))


def _mujoco(layers, deltas, lengths, policy, gamma, obs, memory=None, mix=None) -> Rollout:
    """``memory``: the rows' ``PrevActionEnv`` layer over ``layers`` (None: none); then every observation is the
    MuJoCo one followed by the action just stepped, clipped to the box, as that layer builds it."""
    import mujoco

    m, K = deltas.shape[:2]
    spare = layers[0].rr_fork()  # a pooled simulator of this env id; its MjData is swapped out below
    base = spare.unwrapped
    own = base.data
    pool = getattr(layers[0], "_rr_batch_data", None)
    if pool is None or pool[0] is not base.model or len(pool[1]) < m * K:
        datas = [mujoco.MjData(base.model) for _ in range(m * K)]
        pool = (base.model, datas, views_for(datas))
        layers[0]._rr_batch_data = pool
    datas = pool[1]
    try:
        if obs is None:
            obs = np.stack([layer.unwrapped._get_obs() for layer in layers])
        for i, layer in enumerate(layers):
            snap = layer.rr_capture()
            for j in range(K):
                base.data = datas[i * K + j]
                restore_mujoco(spare, snap)
        base.data = own
        space = layers[0].action_space
        dtype = space.dtype
        # None: an env that mujoco_batch does not reproduce; then step it through gymnasium
        fast = batch_stepper(spare, pool[2]) if FAST_MUJOCO else None

        def step_all(live, actions):
            acts = actions.astype(dtype)
            if fast is not None:
                return fast(live, acts)
            out_o, out_r = [], np.empty(live.size)
            term = np.zeros(live.size, dtype=bool)
            for c, idx in enumerate(live):
                base.data = datas[idx]
                o, r, t, _tr, _info = base.step(acts[c])
                out_o.append(o)
                out_r[c] = r
                term[c] = t
            return np.stack(out_o), out_r, term

        if memory is not None:
            plain, low, high = step_all, space.low.astype(np.float64), space.high.astype(np.float64)
            obs_dtype = memory.observation_space.dtype

            def step_all(live, actions):
                o, r, term = plain(live, actions)
                last = np.clip(actions.astype(dtype).astype(np.float64), low, high)
                return np.concatenate([o.astype(obs_dtype), last.astype(obs_dtype)], axis=1), r, term

        return _loop(m, K, deltas, lengths, policy, gamma, obs, step_all, space.low, space.high, mix)
    finally:
        base.data = own
        spare.close()


def _forks(layers, deltas, lengths, policy, gamma, obs, mix=None) -> Rollout:
    m, K = deltas.shape[:2]
    copies = [layer.rr_fork() for layer in layers for _ in range(K)]
    try:
        if obs is None:
            raise ValueError("closed_loop on non-MuJoCo envs needs the rows' current observations (obs=...)")
        space = layers[0].action_space

        def step_all(live, actions):
            acts = actions.astype(space.dtype)
            remote = [hasattr(copies[i], "step_async") for i in live]
            for c, i in enumerate(live):
                if remote[c]:
                    copies[i].step_async(acts[c])
            results = [copies[i].step_wait() if remote[c] else copies[i].step(acts[c]) for c, i in enumerate(live)]
            o = np.stack([np.asarray(res[0]) for res in results])
            r = np.array([res[1] for res in results], dtype=np.float64)
            t = np.array([res[2] for res in results], dtype=bool)
            return o, r, t

        return _loop(m, K, deltas, lengths, policy, gamma, obs, step_all, space.low, space.high, mix)
    finally:
        for c in copies:
            c.close()


def _in_server(layers, deltas, lengths, policy, gamma, obs) -> Rollout:
    """Each row's env server forks one copy per candidate and runs its rollout with the numpy policy there:
    one request per row, however many candidates and steps."""
    m, K = deltas.shape[:2]
    for i, layer in enumerate(layers):
        layer.rr_rollout_async(deltas[i, :, :int(lengths[i])], policy.spec, gamma)
    parts = [layer.rr_rollout_wait() for layer in layers]
    returns = np.array([[p[0] for p in row] for row in parts], dtype=np.float64)
    alive = np.array([[p[1] for p in row] for row in parts], dtype=bool)
    final = np.array([[np.asarray(p[2]) for p in row] for row in parts])
    steps = np.array([[p[3] for p in row] for row in parts], dtype=np.int64)
    return Rollout(returns, alive, final, steps)


def nominal_rollouts(envs, rows, steps, spec) -> list | None:
    """Nominal virtual rollouts of ``steps[i]`` steps from each row's current state, run inside its env
    server in one request (``spec``: the victim's numpy policy). Per row: (states (s, ...), nominal actions
    (s, d) — the action taken *before* each state —, terminated at the last state). None when the envs do not
    run in servers (then forks are the cheap way) or ``spec`` is None."""
    layers = [exact_layer(envs[int(r)]) for r in rows]
    if spec is None or not all(runs_in_server(layer) for layer in layers):
        return None
    for layer, s in zip(layers, steps):
        # float64 actions, as LAS steps its forked copies (``EnvListSims.virtual_step``): the same numbers
        layer.rr_rollout_async(np.zeros((1, int(s), layer.action_space.shape[0])), spec, 1.0, True, False)
    out = []
    for layer in layers:
        _ret, alive, _obs, _n, states, actions = layer.rr_rollout_wait()[0]
        out.append((states, actions, not alive))
    return out
