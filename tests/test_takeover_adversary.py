"""The ā adversary of the takeover kinds: a tiny training writes a folder the loader reads without unpickling, and
under PR-MDP / NR-MDP what the env executes is exactly what the attack classes say (known answers).

One PPO update (512 steps) against an untrained Hopper agent; every check is an exact equality or a refusal.
"""

from __future__ import annotations

import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from robust_rl.attacks.kinds import parse_kind_threat
from robust_rl.attacks.takeover import PolicyAdversary, PRMDPAttack, mix
from robust_rl.attacks.takeover_learned import CARD_KIND, load_takeover_adversary, takeover_observation
from robust_rl.attacks.threat import load_threat
from robust_rl.errors import UserError
from robust_rl.eval.kind_search import build_kind_attack
from robust_rl.train.adversary_env import training_seeds
from robust_rl.train.takeover_adversary import train_takeover_adversary
from robust_rl.train.takeover_env import TakeoverEnv

ENV = "Hopper-v5"
ALPHAS = (0.2, 0.6)


class _Payload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):  # unpickling this creates the marker file
        return (open, (str(self.marker), "w"))


def _rewrite(src: Path, dest: Path, **members: bytes) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, members.get(item.filename, zin.read(item.filename)))
    return dest


@pytest.fixture(scope="module")
def victim(tiny_models):
    from robust_rl.security.safe_load import load_untrusted

    return load_untrusted(tiny_models("ppo", ENV), env_id=ENV, algo="ppo", obs_norm=None, name="tiny")


@pytest.fixture(scope="module")
def folder(victim, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("takeover") / "adv"
    return train_takeover_adversary(victim, ENV, kind="pr-mdp", alphas=ALPHAS, timesteps=512, seed=1, out=out,
                                    n_envs=2, checkpoints=2, ppo_kwargs={"n_steps": 128, "batch_size": 64})


def _copy(folder: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "copy"
    shutil.copytree(folder, dest)
    return dest


def test_a_tiny_training_writes_a_folder_the_loader_reads(folder: Path) -> None:
    assert {p.name for p in folder.iterdir()} >= {"adversary.zip", "obs_norm.npz", "card.json", "checkpoints"}
    card = json.loads((folder / "card.json").read_text())
    assert card["kind"] == CARD_KIND and card["env_id"] == ENV
    assert card["threat"]["kind"] == "pr-mdp" and card["threat"]["alphas"] == list(ALPHAS)
    assert card["training"]["episode_seed_streams"] == [1000, 1001]
    paths = [c["path"] for c in card["checkpoints"]]
    scores = card["selection"]["victim_return_on_training_seeds"]
    assert card["selection"]["chosen"] in paths and set(scores) == set(paths)
    chosen = folder / card["selection"]["chosen"]
    assert (folder / "adversary.zip").read_bytes() == (chosen / "adversary.zip").read_bytes()
    policy = load_takeover_adversary(folder, alpha=0.5, kind="pr-mdp", env_id=ENV)
    assert policy.in_dim == 11 + 3 + 1  # Hopper's observation, its 3 actions, α


def test_the_loaded_adversary_acts_inside_the_box(folder: Path) -> None:
    import gymnasium as gym

    space = gym.make(ENV).action_space
    policy = load_takeover_adversary(folder, alpha=0.4)
    source = PolicyAdversary(policy, units="unit")
    source.bind(space.low.astype(np.float64), space.high.astype(np.float64))
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=50.0, size=(64, 11))  # far outside what it trained on: still inside the box
    actions = rng.uniform(-1, 1, size=(64, 3))
    u = policy(obs, actions)
    assert u.shape == (64, 3) and np.isfinite(u).all()
    abar = source.act(obs, actions, np.zeros(64, dtype=np.int64), [])
    assert (abar >= space.low).all() and (abar <= space.high).all()
    want = np.clip(space.low + (np.clip(u, -1, 1) + 1) * 0.5 * (space.high - space.low), space.low, space.high)
    assert np.array_equal(abar, want)
    # its observation: the raw obs, the clipped action, α
    x = takeover_observation(obs[:2], actions[:2], 0.4)
    assert x.dtype == np.float32 and np.array_equal(x[:, -1], np.float32([0.4, 0.4]))


def test_under_pr_mdp_the_env_executes_abar_on_takeover_steps_and_the_agents_action_otherwise(folder, victim):
    """The learned attack as the leaderboard builds it (the threat file's suite, the folder), stepped the way the
    evaluator steps it: executed = clip(a + δ) in the env's dtype."""
    from robust_rl.attacks.base import apply

    threat = load_threat("attacks/pr-mdp.yaml")
    attack = build_kind_attack(threat, "learned", budget=0.5, env_id=ENV, adversary=folder, seed=3)
    assert isinstance(attack, PRMDPAttack) and attack.config()["adversary"]["policy_config"]["alpha"] == 0.5
    policy = load_takeover_adversary(folder, alpha=0.5)
    env = victim.make_gym_env(ENV)
    space = env.action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    taken = kept = 0
    attack.reset(1, space)
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        attack.episode_start(np.array([0]))
        done = False
        while not done:
            a = victim.act(obs[None], deterministic=True)
            delta = attack.perturb(victim, obs[None], a, rows=np.array([0]))
            executed = apply(a, delta, low, high).astype(space.dtype)[0]
            u = policy(obs[None], np.clip(a, low, high))
            abar = np.clip(low + (np.clip(u, -1, 1) + 1) * 0.5 * (high - low), low, high)[0]
            assert np.array_equal(attack.last_adversary[0], abar)  # the folder's ā, bit for bit
            if attack.took[0]:
                assert np.array_equal(executed, abar.astype(space.dtype))
                taken += 1
            else:
                assert np.array_equal(executed, np.clip(a[0], low, high).astype(space.dtype))
                kept += 1
            obs, _, term, trunc, _ = env.step(executed)
            done = term or trunc
    env.close()
    assert taken > 0 and kept > 0


def test_the_training_env_runs_the_attack_classes_and_the_training_seed_streams(victim) -> None:
    env = TakeoverEnv(ENV, victim, kind="pr-mdp", alphas=ALPHAS, seed=7)
    seen = [env.reset()[1] for _ in range(3)]
    assert [s["episode_seed"] for s in seen] == [int(s) for s in training_seeds(7, 3)]
    assert {s["alpha"] for s in seen} <= set(ALPHAS)
    x, info = env.reset(options={"episode_seed": 5, "alpha": 0.5})
    assert info == {**info, "episode_seed": 5, "alpha": 0.5} and x[-1] == np.float32(0.5)
    rng = np.random.default_rng(1)
    for _ in range(30):
        nominal = np.clip(env._nominal[0], env.low, env.high)
        x, r, term, trunc, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        executed = info["executed"].astype(np.float32)
        want = info["abar"] if info["took"] else nominal
        assert np.array_equal(executed, want.astype(np.float32)) and r == -info["victim_reward"]
        if term or trunc:
            break
    env.close()
    nr = TakeoverEnv(ENV, victim, kind="nr-mdp", alphas=(0.3,), seed=0)
    nr.reset()
    for _ in range(10):
        nominal = np.clip(nr._nominal[0], nr.low, nr.high)
        _, _, term, trunc, info = nr.step(rng.uniform(-1, 1, 3).astype(np.float32))
        assert np.array_equal(info["executed"].astype(np.float32), mix(nominal, info["abar"], 0.3).astype(np.float32))
        if term or trunc:
            break
    nr.close()


def test_a_hostile_pickle_in_the_folder_is_refused_or_never_read(folder: Path, tmp_path: Path) -> None:
    marker = tmp_path / "PWNED"
    blob = pickle.dumps(_Payload(marker))
    bad = _copy(folder, tmp_path)
    _rewrite(folder / "adversary.zip", bad / "adversary.zip", **{"policy.pth": blob})
    with pytest.raises(UserError, match="weights_only") as info:
        load_takeover_adversary(bad, alpha=0.3)
    assert "\n" not in str(info.value) and not marker.exists()
    # SB3's "data" member (which PPO.load would unpickle) is never read: the weights alone load, nothing runs
    with zipfile.ZipFile(folder / "adversary.zip") as z:
        data = json.loads(z.read("data"))
    data["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": __import__("base64").b64encode(
        blob).decode()}
    _rewrite(folder / "adversary.zip", bad / "adversary.zip", data=json.dumps(data).encode())
    good, same = load_takeover_adversary(folder, alpha=0.3), load_takeover_adversary(bad, alpha=0.3)
    x = np.ones((2, 15), dtype=np.float32)
    assert np.array_equal(good.forward(x), same.forward(x)) and not marker.exists()
    # statistics holding a pickled object are refused (np.load without allow_pickle)
    shutil.copyfile(folder / "adversary.zip", bad / "adversary.zip")
    np.savez(bad / "obs_norm.npz", mean=np.array([_Payload(marker)], dtype=object), var=np.ones(15),
             epsilon=np.float64(1e-8), clip_obs=np.float64(10.0))
    with pytest.raises(UserError, match="obs_norm.npz") as info:
        load_takeover_adversary(bad, alpha=0.3)
    assert "\n" not in str(info.value) and not marker.exists()


@pytest.mark.parametrize("call, match", [
    (lambda f: load_takeover_adversary(f, alpha=1.5), "alpha must be in"),
    (lambda f: load_takeover_adversary(f, alpha=0.9), r"training range \[0.2, 0.6\]"),
    (lambda f: load_takeover_adversary(f, alpha=0.3, kind="nr-mdp"), "trained for 'pr-mdp', not 'nr-mdp'"),
    (lambda f: load_takeover_adversary(f, alpha=0.3, env_id="Walker2d-v5"), "trained on 'Hopper-v5'"),
    (lambda f: load_takeover_adversary(f / "nothing", alpha=0.3), "not found"),
    (lambda f: build_kind_attack(load_threat("attacks/pr-mdp.yaml"), "learned", budget=0.3, env_id=ENV),
     "needs an adversary"),
    (lambda f: build_kind_attack(parse_kind_threat({"kind": "pr-mdp", "budgets": {ENV: [0.3]},
                                                   "suite": {"learned": {"units": "env"}}}), "learned",
                                 budget=0.3, env_id=ENV, adversary=f), "units: unit"),
    (lambda f: train_takeover_adversary("x", ENV, kind="faults", alphas=(0.1,), out=f / "x"), "has no ā adversary"),
    (lambda f: train_takeover_adversary("x", ENV, kind="pr-mdp", alphas=(1.2,), out=f / "x"), "alpha must be in"),
    (lambda f: train_takeover_adversary("x", ENV, kind="pr-mdp", alphas=(), out=f / "x"), "at least one"),
    (lambda f: train_takeover_adversary("x", ENV, kind="pr-mdp", alphas=(0.1,), out=f / "x", init="zeros"),
     "init must be one of universal, none"),
])
def test_bad_input_is_one_line(folder: Path, call, match) -> None:
    with pytest.raises(UserError, match=match) as info:
        call(folder)
    assert "\n" not in str(info.value)


def _score(victim, abar: np.ndarray, alpha: float, seed: int, steps: int) -> float:
    """The victim's return over the first ``steps`` steps of one training episode of stream ``seed`` with the
    constant ā ``abar`` played, stepped through TakeoverEnv (the trainer's own MDP)."""
    env = TakeoverEnv(ENV, victim, kind="pr-mdp", alphas=(alpha,))
    u = 2.0 * (abar - env.low) / (env.high - env.low) - 1.0
    env.reset(options={"episode_seed": int(training_seeds(seed, 1)[0]), "alpha": alpha})
    total = 0.0
    for _ in range(steps):
        _, r, term, trunc, _ = env.step(u)
        total -= r
        if term or trunc:
            break
    env.close()
    return round(total, 3)


def test_the_start_is_the_best_constant_abar_and_step_0_plays_it_exactly(folder: Path, victim) -> None:
    """The actor starts at the universal search's best constant ā (scored at the grid's largest α on the start's
    stream seed·1000 + 997): step_0's policy outputs that u whatever it sees, and no other candidate scored lower."""
    from robust_rl.attacks.takeover import fixed_candidates

    card = json.loads((folder / "card.json").read_text())
    start = card["training"]["init"]
    assert start["mode"] == "universal" and start["alpha"] == max(ALPHAS) and start["seed_stream"] == 1997
    assert card["checkpoints"][0] == {"timesteps": 0, "path": "checkpoints/step_0"}
    assert "checkpoints/step_0" in card["selection"]["victim_return_on_training_seeds"]
    env = TakeoverEnv(ENV, victim, kind="pr-mdp", alphas=ALPHAS)
    low, high = env.low, env.high
    candidates = fixed_candidates(low, high)
    assert start["candidates"] == len(candidates) == 1 + 6 + 8  # Hopper: centre, 2 x 3 axis ends, 2^3 corners
    abar = np.asarray(start["abar"])
    assert any(np.array_equal(abar, c) for c in candidates)
    assert np.allclose(start["u"], 2.0 * (abar - low) / (high - low) - 1.0)
    policy = load_takeover_adversary(folder / "checkpoints" / "step_0", alpha=0.3)
    x = np.random.default_rng(3).normal(scale=5.0, size=(16, policy.in_dim))
    assert np.allclose(policy.forward(x), np.float32(start["u"]), atol=1e-6)  # weights zero: the bias alone
    scores = [_score(victim, c, max(ALPHAS), 1997, start["max_steps"]) for c in candidates]
    assert len(set(scores)) > 1 and start["victim_return"] == min(scores)  # the candidates differ: a real choice
    assert np.array_equal(abar, candidates[int(np.argmin(scores))])


def test_without_a_start_there_is_no_step_0(victim, tmp_path: Path) -> None:
    out = train_takeover_adversary(victim, ENV, kind="pr-mdp", alphas=ALPHAS, timesteps=256, seed=1,
                                   out=tmp_path / "adv", n_envs=2, checkpoints=1, init="none",
                                   ppo_kwargs={"n_steps": 128, "batch_size": 64}, select_episodes=0)
    card = json.loads((out / "card.json").read_text())
    assert card["training"]["init"] == {"mode": "none"}
    assert [c["timesteps"] for c in card["checkpoints"]] == [256]


def test_a_delta_adversary_folder_is_not_an_abar_adversary(folder: Path, tmp_path: Path) -> None:
    bad = _copy(folder, tmp_path)
    card = json.loads((bad / "card.json").read_text())
    (bad / "card.json").write_text(json.dumps({**card, "kind": "robust_rl.learned_adversary"}))
    with pytest.raises(UserError, match="not a takeover-adversary card"):
        load_takeover_adversary(bad, alpha=0.3)


def test_independent_episodes_draw_coins_of_their_own_and_batched_rows_are_unchanged(victim) -> None:
    """A batched run's rows draw from ``row_generators(seed, row)`` as ever; an independent episode (the leaderboard's
    cascade: the attack's generator re-seeded from (attack seed, episode seed)) gets a coin sequence of its own, the
    same one again for the same episode seed."""
    import gymnasium as gym

    from robust_rl.attacks.executed import row_generators
    from robust_rl.eval.worst_case import episode_rng, run_independent

    space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    attack = PRMDPAttack(alpha=0.5, seed=3)
    attack.reset(4, space)
    assert all(np.array_equal(g.random(8), r.random(8)) for g, r in zip(attack.rngs, row_generators(3, 4)))

    def coins(episode_seed):
        attack.rng = episode_rng(3, episode_seed)
        attack.reset(1, space)
        return attack.rngs[0].random(16)

    assert not np.array_equal(coins(11), coins(12)) and np.array_equal(coins(11), coins(11))
    res = run_independent(victim, ENV, PRMDPAttack(alpha=0.5, seed=3), [5, 6])
    again = run_independent(victim, ENV, PRMDPAttack(alpha=0.5, seed=3), [6])
    assert res.records[1]["return"] == again.records[0]["return"]  # an episode's numbers: a function of its seed


def test_per_alpha_selection_keeps_the_joint_choice_and_picks_each_alphas_best(victim, folder, tmp_path) -> None:
    """per_alpha: one constant start per α joins the candidates, each α's pick is its lowest victim return on that
    α's episodes, the loader plays that pick at that α, and the joint choice and scores stay those of the plain run."""
    from robust_rl.attacks.takeover_learned import load_takeover_adversary
    from robust_rl.train.takeover_adversary import constant_start

    out = train_takeover_adversary(victim, ENV, kind="pr-mdp", alphas=ALPHAS, timesteps=512, seed=1,
                                   out=tmp_path / "per", n_envs=2, checkpoints=2, per_alpha=True,
                                   ppo_kwargs={"n_steps": 128, "batch_size": 64})
    plain = json.loads((folder / "card.json").read_text())["selection"]
    card = json.loads((out / "card.json").read_text())
    sel = card["selection"]
    shared = {p: v for p, v in sel["victim_return_on_training_seeds"].items() if "constant_alpha" not in p}
    assert shared == plain["victim_return_on_training_seeds"]
    consts = [c for c in card["checkpoints"] if "alpha" in c]
    assert [c["alpha"] for c in consts] == list(ALPHAS)
    per = sel["victim_return_per_alpha"]
    for j, alpha in enumerate(ALPHAS):
        pick = sel["per_alpha"][f"{alpha:g}"]
        assert per[pick][j] == min(v[j] for v in per.values())
        played = load_takeover_adversary(out, alpha=alpha)
        direct = load_takeover_adversary(out / pick, alpha=alpha)
        x = np.random.default_rng(j).normal(size=(4, played.in_dim))
        assert np.array_equal(played.forward(x), direct.forward(x))
    for c, alpha in zip(consts, ALPHAS):  # each constant start outputs its α's best constant, whatever it sees
        want = constant_start(victim, ENV, kind="pr-mdp", alpha=alpha, seed=1)["u"]
        got = load_takeover_adversary(out / c["path"], alpha=alpha).forward(np.random.default_rng(0).normal(
            size=(3, card["observation"]["dim"])))
        assert np.allclose(got, np.float32(want), atol=1e-6)
