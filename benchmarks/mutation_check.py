"""Mutation check: apply small bugs ("mutants") to the core and report which tests catch each one.

Every mutant is applied to a temporary copy of the repository (``git archive HEAD``, or the working tree with
``--worktree``), never to the checkout itself; pytest runs in the copy with ``PYTHONPATH`` pointing at it and
``-p no:cacheprovider``. A baseline run of the same tests on the unmutated copy must pass first, so a failure
under a mutant is the mutant's doing. A mutant is *caught* when at least one test fails.

    python benchmarks/mutation_check.py                   # all mutants -> benchmarks/results/mutation_check.json
    python benchmarks/mutation_check.py --only las-charge-l1   # one mutant (no result file written)
    python benchmarks/mutation_check.py --only resume-from-scratch --merge   # ... its row replaced in the file

Each mutant runs the test files of its area (listed in the output), not the whole suite, to keep the check
at a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

VECNORM_TESTS = ["tests/test_obs_normalization.py", "tests/test_victims.py",
                 "tests/test_zoo.py::test_agent_loads_by_name_and_replays_its_card[ppo-Hopper-v5]"]

# name, what it breaks, file, exact text, replacement, test files to run
MUTANTS = [
    ("proj-l1-threshold", "ℓ1 ball projection: soft threshold divided by ρ + 1 instead of ρ",
     "robust_rl/attacks/projections.py",
     "theta = (css[np.arange(len(xo)), last] - ro) / (last + 1)",
     "theta = (css[np.arange(len(xo)), last] - ro) / (last + 2)",
     ["tests/test_projections.py", "tests/test_attacks.py"]),
    ("proj-mixed-temporal-norm", "mixed projection: the row norms projected in the spatial norm, not the temporal",
     "robust_rl/attacks/projections.py",
     "v = project_lp_ball_np(n, radius, pt)",
     "v = project_lp_ball_np(n, radius, ps)",
     ["tests/test_projections.py", "tests/test_attacks.py"]),
    ("las-charge-l1", "LAS charges its window budget in ℓ1 whatever the temporal norm (over-charge under ℓ2)",
     "robust_rl/attacks/las.py",
     "if self.temporal_p == 1.0:\n            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)",
     "if True:\n            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)",
     ["tests/test_attacks.py"]),
    ("las-charge-l2", "LAS charges its window budget in ℓ2 whatever the temporal norm (under-charge under ℓ1)",
     "robust_rl/attacks/las.py",
     "if self.temporal_p == 1.0:\n            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)",
     "if False:\n            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)",
     ["tests/test_attacks.py"]),
    ("budget-cap-l2", "per-step budget check: δ projected onto the ℓ2 ball whatever the spatial norm",
     "robust_rl/attacks/base.py",
     "proj = project_lp_ball_np(raw, self._cap(rows[idx]), self.spatial_p)",
     "proj = project_lp_ball_np(raw, self._cap(rows[idx]), 2)",
     ["tests/test_attacks.py"]),
    ("mujoco-restore-state-only", "MuJoCo restore: integration state only (mj_setState), no mj_forward, no "
     "derived fields",
     "robust_rl/envs/mujoco_state.py",
     "    mujoco.mj_copyData(base.data, base.model, snap._data)\n",
     "    _spec = mujoco.mjtState.mjSTATE_INTEGRATION\n"
     "    _state = __import__('numpy').empty(mujoco.mj_stateSize(base.model, _spec))\n"
     "    mujoco.mj_getState(base.model, snap._data, _state, _spec)\n"
     "    mujoco.mj_setState(base.model, base.data, _state, _spec)\n",
     ["tests/test_snapshots.py"]),
    ("mujoco-restore-forward", "MuJoCo restore: integration state + mj_forward (the old restore; derived fields "
     "recomputed from the new qpos)",
     "robust_rl/envs/mujoco_state.py",
     "    mujoco.mj_copyData(base.data, base.model, snap._data)\n",
     "    _spec = mujoco.mjtState.mjSTATE_INTEGRATION\n"
     "    _state = __import__('numpy').empty(mujoco.mj_stateSize(base.model, _spec))\n"
     "    mujoco.mj_getState(base.model, snap._data, _state, _spec)\n"
     "    mujoco.mj_setState(base.model, base.data, _state, _spec)\n"
     "    mujoco.mj_forward(base.model, base.data)\n",
     ["tests/test_snapshots.py"]),
    ("mujoco-restore-no-rng", "MuJoCo restore: the env's RNG state is not restored",
     "robust_rl/envs/mujoco_state.py",
     "    base.np_random.bit_generator.state = snap.rng_state\n",
     "    pass\n",
     ["tests/test_snapshots.py"]),
    ("vecnormalize-no-mean", "VecNormalize application: the mean is not subtracted",
     "robust_rl/agents/victims.py",
     "return np.clip((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs).astype(np.float32)",
     "return np.clip(obs / self.std, -self.clip_obs, self.clip_obs).astype(np.float32)",
     VECNORM_TESTS),
    ("vecnormalize-eps-outside", "VecNormalize application: ε added outside the square root (sqrt(var) + ε)",
     "robust_rl/agents/victims.py",
     "self.std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)",
     "self.std = np.sqrt(np.asarray(var, dtype=np.float64)) + epsilon",
     VECNORM_TESTS),
    ("resume-from-scratch", "training resume ignores the checkpoint and restarts from scratch",
     "robust_rl/train/runner.py",
     "    latest = checkpointer.latest()\n",
     "    latest = None\n",
     ["tests/test_train.py::test_killed_training_resumes_from_its_last_checkpoint"]),
]


def _copy_repo(dest: Path, worktree: bool) -> None:
    if worktree:
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(
            ".git", ".venv", "__pycache__", "*.pyc", ".pytest_cache", ".ruff_cache", "runs", "reports", "*.egg-info"))
        return
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", "HEAD"], check=True, capture_output=True).stdout
    dest.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(tar)) as archive:
        archive.extractall(dest, filter="data")


def _pytest(copy: Path, tests: list[str], timeout: float) -> tuple[int, list[str], float, str]:
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1", "OMP_NUM_THREADS": "1"}
    t0 = time.time()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfE",
                               "-W", "ignore::DeprecationWarning", *tests], cwd=copy, env=env,
                              capture_output=True, text=True, timeout=timeout)
        out, code = proc.stdout + proc.stderr, proc.returncode
    except subprocess.TimeoutExpired as exc:
        out, code = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else (exc.stdout or ""), -9
    failed = sorted(set(re.findall(r"^(?:FAILED|ERROR) (\S+)", out, flags=re.M)))
    summary = next((ln for ln in reversed(out.strip().splitlines()) if " in " in ln), "")
    return code, failed, time.time() - t0, summary


def _grouped(node_ids: list[str]) -> str:
    """'test_a (3 params), test_b' from pytest node ids."""
    counts: dict[str, int] = {}
    for node in node_ids:
        func = node.split("::")[-1].split("[")[0]
        counts[func] = counts.get(func, 0) + 1
    return ", ".join(f"`{f}`" + (f" ({n} cases)" if n > 1 else "") for f, n in counts.items()) or "none"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="run only these mutants")
    parser.add_argument("--merge", action="store_true", help="with --only: replace these mutants' rows in the "
                        "result file (each row records the commit it ran on)")
    parser.add_argument("--worktree", action="store_true", help="copy the working tree instead of HEAD")
    parser.add_argument("--timeout", type=float, default=1200.0, help="seconds per pytest run")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mutation_check.json"))
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m[0] in args.only]
    if args.only and len(chosen) != len(args.only):
        parser.error(f"unknown mutant; choose from {', '.join(m[0] for m in MUTANTS)}")
    load_before = os.getloadavg()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    rows, baselines = [], {}
    with tempfile.TemporaryDirectory(prefix="mutation-check-") as tmp:
        base = Path(tmp) / "base"
        _copy_repo(base, args.worktree)
        for name, what, rel, old, new, tests in chosen:
            key = tuple(tests)
            if key not in baselines:  # the same tests on the unmutated copy must pass
                code, failed, secs, summary = _pytest(base, tests, args.timeout)
                baselines[key] = {"tests": tests, "passed": code == 0, "failed": failed, "seconds": round(secs, 1),
                                  "summary": summary}
                print(f"baseline {' '.join(tests)}: {summary}", flush=True)
            copy = Path(tmp) / name
            shutil.copytree(base, copy)
            path = copy / rel
            text = path.read_text()
            if text.count(old) != 1:
                raise SystemExit(f"mutant {name}: the text to mutate occurs {text.count(old)} times in {rel}; "
                                 "update MUTANTS to the current code")
            path.write_text(text.replace(old, new))
            code, failed, secs, summary = _pytest(copy, tests, args.timeout)
            shutil.rmtree(copy, ignore_errors=True)
            caught_by = [f for f in failed if f not in baselines[key]["failed"]]  # new failures only
            caught = bool(caught_by) or (code != 0 and baselines[key]["passed"])
            rows.append({"mutant": name, "what": what, "file": rel, "tests_run": tests, "caught": caught,
                         "commit": commit,
                         "caught_by": caught_by,
                         "seconds": round(secs, 1), "summary": summary})
            print(f"{name}: {'CAUGHT' if caught else 'NOT CAUGHT'} by {len(rows[-1]['caught_by'])} tests "
                  f"({secs:.0f} s)", flush=True)
    print("\n| mutant | what it breaks | caught | caught by (tests failing) |\n|---|---|---|---|")
    for r in rows:
        print(f"| `{r['mutant']}` | {r['what']} | {'yes' if r['caught'] else '**no**'} | "
              f"{_grouped(r['caught_by'])} |")
    out = Path(args.out)
    if args.only and args.merge and out.is_file():
        old = json.loads(out.read_text())
        names = [m[0] for m in MUTANTS]
        kept = {r["mutant"]: {**r, "commit": r.get("commit", old.get("commit"))} for r in old["mutants"]}
        kept.update({r["mutant"]: r for r in rows})
        rows = sorted(kept.values(), key=lambda r: names.index(r["mutant"]) if r["mutant"] in names else 99)
        baselines = {tuple(b["tests"]): b for b in old.get("baselines", [])} | baselines
    if not args.only or args.merge:
        result = {"mutants": rows, "baselines": list(baselines.values()),
                  "all_caught": all(r["caught"] for r in rows), "source": "worktree" if args.worktree else "HEAD",
                  "commit": commit, "commits": sorted({r["commit"] for r in rows}),
                  "load_avg_before": [round(x, 2) for x in load_before],
                  "load_avg_after": [round(x, 2) for x in os.getloadavg()],
                  "python": sys.version.split()[0], "created": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp_out = out.with_name(out.name + ".tmp")
        tmp_out.write_text(json.dumps(result, indent=1) + "\n")
        os.replace(tmp_out, out)
        print(f"\nwrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
    return 0 if all(r["caught"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
