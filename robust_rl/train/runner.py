"""``train()``: one recipe + one env id -> a reproducible, resumable run folder.

A run folder keeps everything needed to reproduce and audit it (rl-zoo habit)::

    <out>/<algo>-<env_id>-s<seed>/
      config.yaml        resolved hyperparameters, seed, timesteps, adversary
      command.txt        the exact command line
      model.zip          final model            vecnormalize.pkl   VecNormalize statistics (if used)
      evaluations.npz    evaluation curve (SB3 EvalCallback format)
      checkpoints/step-<n>/   last checkpoints (model, statistics, replay buffer); a killed run resumes here
      done.json          written last: timesteps, wall time
      init-memory/       with prev_action and a vanilla init_from: the init model widened by zero input columns
                         for the appended action, and its statistics (robust_rl.train.memory_init)

Every file is written to a temporary name and renamed, so a kill never leaves a half-written file.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robust_rl._portable import portable_command
from robust_rl.agents.registry import algo_class, canonical_algo
from robust_rl.errors import UserError
from robust_rl.io import atomic_dir, atomic_path, atomic_write
from robust_rl.train.recipes import RecipeError, resolve_recipe, split_recipe


def run_name(algo: str, env_id: str, seed: int) -> str:
    return f"{canonical_algo(algo)}-{env_id}-s{seed}"


def _normalize_kwargs(value: Any) -> dict[str, Any] | None:
    """VecNormalize's keyword arguments from a recipe's ``normalize`` (None or false: off; true: the defaults; a
    mapping: those keys). ``split_recipe``'s entry schema has already refused any other value and unknown keys."""
    if value is None or value is False:
        return None
    return {} if value is True else dict(value)


def build_vec_env(env_id: str, *, n_envs: int, seed: int, env_kwargs: dict | None = None,
                  vec_env: str = "dummy", exact: bool = False, prev_action: bool = False):
    """SB3 VecEnv of ``n_envs`` monitored envs. ``exact=True`` builds them with ``robust_rl.envs.make_env``
    (exact snapshots, needed by a LAS adversary in the loop). ``prev_action=True`` appends the last executed
    action to the observation (``robust_rl.envs.prev_action.PrevActionEnv``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from robust_rl.envs import check_env_id

    check_env_id(env_id)
    if vec_env not in ("dummy", "subproc"):
        raise RecipeError(f"vec_env: expected 'dummy' or 'subproc', got {vec_env!r}")
    cls = SubprocVecEnv if vec_env == "subproc" else DummyVecEnv
    wrap = None
    if prev_action:
        from robust_rl.envs.prev_action import PrevActionEnv as wrap
    if exact:
        from robust_rl.envs import make_env

        def factory(**kw):
            return make_env(env_id, **kw)

        return make_vec_env(factory, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=cls,
                            wrapper_class=wrap)
    # no render mode unless the recipe asks for one: SB3's make_vec_env defaults to render_mode="rgb_array",
    # with which LunarLander keeps a Box2D particle body per engine firing (aged only in render()), ~5x the
    # CPU of a training step (benchmarks/atla_cost.py --shipped-plain); the lander's dynamics do not see them
    env_kwargs = {"render_mode": None, **(env_kwargs or {})}
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=cls, wrapper_class=wrap)


class _Checkpointer:
    """Atomic checkpoints under ``run_dir/checkpoints``; keeps the newest ``keep``."""

    def __init__(self, run_dir: Path, keep: int = 2):
        self.dir = run_dir / "checkpoints"
        self.keep = keep

    def latest(self) -> Path | None:
        if not self.dir.is_dir():
            return None
        done = sorted(p for p in self.dir.glob("step-*") if (p / "meta.json").is_file())
        return done[-1] if done else None

    def save(self, model, wall_s: float, cpu_s: float = 0.0) -> Path:
        from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

        self.dir.mkdir(parents=True, exist_ok=True)
        step = int(model.num_timesteps)
        final = self.dir / f"step-{step:010d}"
        with atomic_dir(final) as tmp:
            model.save(tmp / "model.zip")
            venv = model.get_vec_normalize_env()
            if venv is not None:
                venv.save(str(tmp / "vecnormalize.pkl"))
            if isinstance(model, OffPolicyAlgorithm):
                model.save_replay_buffer(tmp / "replay_buffer.pkl")
            (tmp / "meta.json").write_text(json.dumps({"num_timesteps": step, "wall_s": wall_s, "cpu_s": cpu_s}))
        for old in sorted(p for p in self.dir.glob("step-*"))[: -self.keep]:
            shutil.rmtree(old, ignore_errors=True)
        return final


def _callbacks(run_dir: Path, model_env, eval_env, runner: dict, n_envs: int, checkpointer: _Checkpointer,
               wall_offset: float, prior_evals: dict | None, cpu_offset: float = 0.0):
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class Checkpoint(BaseCallback):
        def __init__(self, every: int):
            super().__init__()
            self.every, self.t0, self.c0 = every, time.time(), time.process_time()
            self.next = None

        def _on_training_start(self) -> None:
            from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

            self.next = (self.num_timesteps // self.every + 1) * self.every
            # On-policy: save at rollout boundaries only, so that a resumed run trains on the same number of
            # whole rollouts and ends at the same step count as an uninterrupted one.
            self.on_policy = isinstance(self.model, OnPolicyAlgorithm)

        def _maybe_save(self) -> None:
            if self.num_timesteps >= self.next:
                checkpointer.save(self.model, wall_offset + time.time() - self.t0,
                                  cpu_offset + time.process_time() - self.c0)
                while self.next <= self.num_timesteps:
                    self.next += self.every

        def _on_step(self) -> bool:
            if not self.on_policy:
                self._maybe_save()
            return True

        def _on_rollout_end(self) -> None:
            if self.on_policy:
                self._maybe_save()

    class CpuBudget(BaseCallback):
        """Stop learning once this process has used ``budget`` CPU seconds (over all resumes)."""

        def __init__(self, budget: float):
            super().__init__()
            self.budget, self.c0 = float(budget), time.process_time()

        def _on_step(self) -> bool:
            return cpu_offset + time.process_time() - self.c0 < self.budget

    class StepEval(EvalCallback):
        """EvalCallback on a schedule of total env steps (multiples of ``every``), so that a resumed run
        keeps evaluating at the same steps as an uninterrupted one."""

        def __init__(self, every: int, **kwargs):
            super().__init__(eval_freq=1, **kwargs)
            self.every, self._next = every, None

        def _on_step(self) -> bool:
            if self._next is None:
                self._next = (self.num_timesteps // self.every + 1) * self.every
            if self.num_timesteps < self._next:
                return True
            while self._next <= self.num_timesteps:
                self._next += self.every
            return super()._on_step()

    eval_cb = StepEval(int(runner.get("eval_freq", 25_000)), eval_env=eval_env,
                       n_eval_episodes=int(runner.get("eval_episodes", 5)), log_path=str(run_dir),
                       deterministic=True, verbose=0)
    if prior_evals:
        eval_cb.evaluations_timesteps = list(prior_evals["timesteps"])
        eval_cb.evaluations_results = [list(r) for r in prior_evals["results"]]
        eval_cb.evaluations_length = [list(r) for r in prior_evals["ep_lengths"]]
    callbacks = [Checkpoint(int(runner.get("checkpoint_freq", 50_000))), eval_cb]
    if runner.get("max_cpu_s"):
        callbacks.append(CpuBudget(float(runner["max_cpu_s"])))
    return callbacks


def train(
    recipe: str | Path,
    env_id: str,
    *,
    seed: int = 0,
    timesteps: int | None = None,
    out: str | Path = "runs",
    name: str | None = None,
    tensorboard: str | Path | None = None,
    adversary: dict[str, Any] | None = None,
    init_from: str | Path | None = None,
    cpu_budget: float | None = None,
    progress: bool = True,
    threads: int | None = 1,
    verbose: int = 0,
) -> Path:
    """Train ``recipe``'s algorithm on ``env_id``; returns the run folder (resumes one left by a kill).

    ``adversary`` (e.g. ``{"attack": "las", "budget": 4, "horizon": 5, "prob": 0.5}``) puts an attack in
    the loop; ``init_from`` starts from an existing model (fine-tuning a vanilla agent into a hardened one; with
    ``prev_action: true`` a vanilla model, whose observation lacks the appended action, is first widened by zero
    input columns, ``robust_rl.train.memory_init``, so training starts from exactly its policy);
    ``cpu_budget`` stops training after that many CPU seconds of this process (the run is then final).
    """
    import torch

    if threads:
        torch.set_num_threads(int(threads))
    hp = resolve_recipe(recipe, env_id, adversary=adversary)
    try:
        algo = canonical_algo(hp.pop("algo"))
    except UserError as exc:
        raise RecipeError(f"{exc} (recipe {str(recipe)!r}: set 'algo:' in it or name the file <algo>.yaml)") from None
    cls = algo_class(algo)
    if cpu_budget is not None:
        if not cpu_budget > 0:
            raise RecipeError(f"cpu budget must be > 0 seconds, got {cpu_budget}")
        hp["max_cpu_s"] = float(cpu_budget)
    runner, algo_kwargs = split_recipe(hp, cls)
    total = int(timesteps if timesteps is not None else runner.get("n_timesteps", 0))
    if total <= 0:
        raise RecipeError(f"n_timesteps must be a positive integer, got {total}; pass --timesteps N")
    n_envs = int(runner.get("n_envs", 1))
    run_dir = Path(out) / (name or run_name(algo, env_id, seed))
    if (run_dir / "done.json").is_file():
        return run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {"algo": algo, "env_id": env_id, "seed": seed, "n_timesteps": total,
              "recipe_file": str(recipe), "hyperparameters": hp, "init_from": str(init_from) if init_from else None}
    atomic_write(run_dir / "config.yaml", yaml.safe_dump(config, sort_keys=False))
    atomic_write(run_dir / "command.txt", portable_command([Path(sys.argv[0]).name, *sys.argv[1:]]) + "\n")

    adv_cfg = runner.get("adversary")
    venv = build_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=runner.get("env_kwargs"),
                         vec_env=runner.get("vec_env", "dummy"), exact=bool(adv_cfg),
                         prev_action=bool(runner.get("prev_action")))
    eval_env = build_vec_env(env_id, n_envs=1, seed=seed + 10_000, env_kwargs=runner.get("env_kwargs"),
                             prev_action=bool(runner.get("prev_action")))
    norm = _normalize_kwargs(runner.get("normalize"))
    checkpointer = _Checkpointer(run_dir)
    latest = checkpointer.latest()
    init_from = init_from or runner.get("init_from")
    if init_from is not None:
        from robust_rl.agents.loading import resolve_agent_path

        init_from = resolve_agent_path(init_from)
        if latest is None:  # a resumed run loads its checkpoint instead
            from robust_rl.train.memory_init import check_init_spaces, expand_for_prev_action

            if check_init_spaces(init_from, venv.observation_space, venv.action_space,
                                 prev_action=bool(runner.get("prev_action"))):
                init_from = expand_for_prev_action(init_from, venv.observation_space, venv.action_space,
                                                   run_dir / "init-memory", algo_cls=cls)
    if adv_cfg:  # below VecNormalize: the adversary sees raw observations, like the evaluator
        from robust_rl.train.adversarial import MirrorVecEnv
        from robust_rl.train.wiring import wrap_adversary

        venv = wrap_adversary(venv, adv_cfg, seed=seed)
        # SB3's EvalCallback copies VecNormalize statistics by walking both wrapper chains in lockstep.
        eval_env = MirrorVecEnv(eval_env)

    from stable_baselines3.common.vec_env import VecNormalize

    if norm is not None:
        stats = (latest / "vecnormalize.pkl") if latest else None
        if stats is None and init_from is not None and (Path(init_from).parent / "vecnormalize.pkl").is_file():
            stats = Path(init_from).parent / "vecnormalize.pkl"
        if stats is not None and stats.is_file():
            venv = VecNormalize.load(str(stats), venv)
            venv.training = True
        else:
            venv = VecNormalize(venv, **norm)
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                **{k: v for k, v in norm.items() if k in ("clip_obs", "epsilon")})
    wall_offset, cpu_offset, prior = 0.0, 0.0, None
    tb = str(tensorboard) if tensorboard else None
    if latest is not None:
        model = cls.load(latest / "model.zip", env=venv, tensorboard_log=tb, device="cpu")
        if (latest / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(latest / "replay_buffer.pkl")
        meta = json.loads((latest / "meta.json").read_text())
        wall_offset = float(meta["wall_s"])
        cpu_offset = float(meta.get("cpu_s", 0.0))
        if (run_dir / "evaluations.npz").is_file():
            prior = dict(np.load(run_dir / "evaluations.npz"))
    elif init_from is not None:
        # Fine-tuning: the saved network, with the recipe's hyperparameters (SB3's load(**kwargs) sets them and
        # rebuilds buffers and schedules); exploration noise is rebuilt from the recipe too.
        from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

        load_kwargs = {k: v for k, v in algo_kwargs.items() if k not in ("policy", "policy_kwargs")}
        if issubclass(cls, OffPolicyAlgorithm):
            load_kwargs.setdefault("action_noise", None)
        model = cls.load(init_from, env=venv, tensorboard_log=tb, device="cpu", **load_kwargs)
        model.set_random_seed(seed)
    else:
        model = cls(env=venv, seed=seed, tensorboard_log=tb, verbose=verbose, device="cpu", **algo_kwargs)
    callbacks = _callbacks(run_dir, venv, eval_env, runner, n_envs, checkpointer, wall_offset, prior, cpu_offset)
    if adv_cfg:
        from robust_rl.train.wiring import adversary_callbacks

        callbacks = adversary_callbacks(adv_cfg, env_id=env_id, seed=seed, run_dir=run_dir) + callbacks
    remaining = total - int(model.num_timesteps if latest is not None else 0)
    t0, c0 = time.time(), time.process_time()
    import warnings

    # EvalCallback compares wrapper types of the train and eval envs; the adversary wrapper differs on purpose.
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=callbacks, progress_bar=progress,
                    reset_num_timesteps=latest is None, tb_log_name=run_dir.name)
    wall = wall_offset + time.time() - t0
    cpu = cpu_offset + time.process_time() - c0  # this process only (env servers of Box2D envs not included)
    with atomic_path(run_dir / "model.zip") as tmp:
        model.save(tmp)
    vn = model.get_vec_normalize_env()
    if vn is not None:
        with atomic_path(run_dir / "vecnormalize.pkl") as tmp:
            vn.save(str(tmp))
    atomic_write(run_dir / "done.json", json.dumps(
        {"num_timesteps": int(model.num_timesteps), "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
         "stopped_by_cpu_budget": bool(runner.get("max_cpu_s")) and int(model.num_timesteps) < total}, indent=1))
    venv.close()
    eval_env.close()
    return run_dir
