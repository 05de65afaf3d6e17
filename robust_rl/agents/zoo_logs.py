"""The rl-baselines3-zoo logs tree (``logs/<algo>/<EnvId>_<N>/``): spotting a logs root, picking a run by --exp-id."""

from __future__ import annotations

from pathlib import Path

from robust_rl.errors import UserError, short


def _env_from_run_name(name: str) -> str | None:
    """``Hopper-v5_1`` -> ``Hopper-v5`` (rl-zoo appends ``_<N>``)."""
    head, sep, tail = name.rpartition("_")
    return head if sep and tail.isdigit() and head else None


def _run_ids(algo_dir: Path, env_id: str) -> dict[int, Path]:
    """``{N: algo_dir/<env_id>_N}`` for every experiment folder of ``env_id`` (rl_zoo3's get_latest_run_id)."""
    out = {}
    if algo_dir.is_dir():
        for d in algo_dir.iterdir():
            head, sep, tail = d.name.rpartition("_")
            if d.is_dir() and sep and head == env_id and tail.isdigit():
                out[int(tail)] = d
    return out


def is_zoo_logs(path: str | Path, algo: str | None) -> bool:
    """Whether ``path`` is an rl-zoo logs root (``logs/``, holding ``<algo>/<EnvId>_<N>/``) or one of its algo
    folders (``logs/<algo>/``) for the algorithm ``algo``, rather than a run folder itself."""
    path = Path(path)
    if algo is None or not path.is_dir():
        return False
    algo_dir = path / algo.lower() if (path / algo.lower()).is_dir() else path if path.name == algo.lower() else None
    if algo_dir is None:
        return False
    return any(_env_from_run_name(d.name) is not None for d in algo_dir.iterdir() if d.is_dir())


def zoo_run_folder(logs: str | Path, algo: str | None, env_id: str | None, exp_id: int = 0) -> Path:
    """rl_zoo3's ``-f logs --algo ALGO --env ENV --exp-id N``: the run folder ``logs/<algo>/<ENV>_<N>/``, where
    ``exp_id`` 0 is the latest experiment (the highest N), as in ``rl_zoo3.enjoy``. ``logs`` may also be the algo
    folder ``logs/<algo>/`` itself. One-line UserError naming what is there when the run is not."""
    logs = Path(logs)
    if isinstance(exp_id, bool) or not isinstance(exp_id, int) or exp_id < 0:
        raise UserError(f"--exp-id {short(exp_id)} must be a whole number >= 0 (0: the latest experiment)")
    if not logs.is_dir():
        raise UserError(f"rl-zoo logs folder {str(logs)!r} not found; pass the folder rl_zoo3 trained into (-f)")
    if not algo or not env_id:
        missing = " and ".join(f for f, v in (("--algo", algo), ("--env", env_id)) if not v)
        raise UserError(f"{str(logs)!r} is an rl-zoo logs folder: pass {missing} to pick a run in it "
                        "(logs/<algo>/<env>_<N>/), and --exp-id N (default: the latest)")
    key = algo.lower()
    algo_dir = logs if logs.name == key and not (logs / key).is_dir() else logs / key
    if not algo_dir.is_dir():
        have = sorted(d.name for d in logs.iterdir() if d.is_dir())
        have_text = ", ".join(have)[:200] or "none"
        raise UserError(f"rl-zoo logs folder {str(logs)!r} has no {key}/ runs (algorithms there: {have_text}); "
                        "check --algo")
    runs = _run_ids(algo_dir, env_id)
    if not runs:
        envs = sorted({e for d in algo_dir.iterdir() if d.is_dir() and (e := _env_from_run_name(d.name))})
        envs_text = ", ".join(envs)[:200] or "none"
        raise UserError(f"{str(algo_dir)!r} has no run of {env_id} ({env_id}_<N>/; envs there: {envs_text}); "
                        "check --env")
    if exp_id == 0:
        return runs[max(runs)]
    if exp_id not in runs:
        ids = ", ".join(map(str, sorted(runs)))
        raise UserError(f"{str(algo_dir)!r} has no experiment {exp_id} of {env_id} (experiments there: {ids}); "
                        "pass one of them to --exp-id, or 0 for the latest")
    return runs[exp_id]
