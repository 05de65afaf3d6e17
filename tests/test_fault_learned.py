"""The faults kind's learned attack: a trigger chooses the onset online (``TriggeredFault``), PPO trains it
(``robust_rl.train.fault_adversary``), its folder is read without unpickling, and the evaluator, the training MDP
and the CLI play it identically."""

from __future__ import annotations

import json
import pickle
import zipfile

import numpy as np
import pytest

from robust_rl.attacks.base import apply
from robust_rl.attacks.fault_learned import TriggeredFault, fault_observation, load_fault_trigger
from robust_rl.attacks.faults import FaultAttack
from robust_rl.attacks.threat import load_threat
from robust_rl.errors import UserError
from robust_rl.eval.evaluate import evaluate
from robust_rl.eval.kind_search import build_kind_attack
from tests.test_threat_kinds import BOX, Linear, _agent_actions, _drive

SCRIPT = _agent_actions(40)
LL = "LunarLanderContinuous-v3"


def at_step(k):
    """A trigger that fires from step k on (the fixed onset k, decided online)."""
    return lambda obs, actions, t: np.asarray(t, dtype=np.float64) - (k - 0.5)


@pytest.mark.parametrize("fault, extra", [("stuck", {"actuators": [1]}), ("drop", {"actuators": [0, 2]}),
                                          ("delay", {"k": 3}), ("gain", {"actuators": [2], "gain": 0.25})])
@pytest.mark.parametrize("onset", [0, 7])
def test_a_trigger_firing_at_k_is_the_fixed_fault_with_onset_k(fault, extra, onset):
    got, dg = _drive(TriggeredFault(fault=fault, trigger=at_step(onset), **extra), SCRIPT, rows=2)
    want, dw = _drive(FaultAttack(fault=fault, onset=onset, **extra), SCRIPT, rows=2)
    assert np.array_equal(got, want) and np.array_equal(dg, dw)


@pytest.mark.parametrize("fault, extra", [("stuck", {"actuators": [0]}), ("drop", {"actuators": [1]}),
                                          ("delay", {"k": 2}), ("gain", {"actuators": [0], "gain": 0.5})])
def test_a_silent_trigger_with_latest_k_is_the_fixed_fault_at_k(fault, extra):
    never = lambda obs, actions, t: -np.ones(len(t))  # noqa: E731
    got, dg = _drive(TriggeredFault(fault=fault, trigger=never, latest=6, **extra), SCRIPT, rows=2)
    want, dw = _drive(FaultAttack(fault=fault, onset=6, **extra), SCRIPT, rows=2)
    assert np.array_equal(got, want) and np.array_equal(dg, dw)
    early, _ = _drive(TriggeredFault(fault=fault, trigger=at_step(2), latest=6, **extra), SCRIPT, rows=2)
    fixed2, _ = _drive(FaultAttack(fault=fault, onset=2, **extra), SCRIPT, rows=2)
    assert np.array_equal(early, fixed2)  # a trigger that fires first wins


def test_rows_fire_on_their_own_steps_and_once():
    calls = []

    def trigger(obs, actions, t):  # row r's observations carry r: row 0 fires at step 3, row 1 at step 9
        calls.append(len(t))
        return np.where(obs[:, 0] == 0, t - 2.5, t - 8.5)

    attack = TriggeredFault(fault="drop", actuators=[0], trigger=trigger)
    attack.reset(2, BOX)
    low, high = BOX.low.astype(np.float64), BOX.high.astype(np.float64)
    obs = np.array([[0.0] * 4, [1.0] * 4])
    executed = []
    for a in SCRIPT[:15]:
        batch = np.tile(a, (2, 1))
        executed.append(apply(batch, attack.perturb(None, obs, batch), low, high))
    executed = np.stack(executed)
    assert list(attack.onsets) == [3, 9]
    assert (executed[3:, 0, 0] == 0).all() and (executed[:3, 0, 0] == SCRIPT[:3, 0]).all()
    assert (executed[9:, 1, 0] == 0).all() and (executed[:9, 1, 0] == SCRIPT[:9, 0]).all()
    assert calls == [2] * 4 + [1] * 6  # steps 0-3 ask both rows, 4-9 row 1 only; a row that fired is never asked again


def test_a_trigger_that_never_fires_is_the_clean_run():
    victim = Linear("Pendulum-v1")
    never = TriggeredFault(fault="drop", actuators=None, trigger=lambda o, a, t: -np.ones(len(t)))
    attacked = evaluate(victim, "Pendulum-v1", never, episodes=2, seed=4)
    clean = evaluate(victim, "Pendulum-v1", None, episodes=2, seed=4)
    assert np.array_equal(attacked.returns, clean.returns)


def test_bad_triggers_are_one_line_errors():
    with pytest.raises(UserError, match="needs trigger"):
        TriggeredFault(fault="drop").reset(1, BOX)
    attack = TriggeredFault(fault="drop", trigger=lambda o, a, t: np.array([np.nan]))
    attack.reset(1, BOX)
    with pytest.raises(UserError, match="one finite number per row"):
        attack.perturb(None, np.zeros((1, 4)), SCRIPT[:1])


def test_fault_observation_layout():
    x = fault_observation(np.arange(6.0).reshape(2, 3), np.ones((2, 2)), np.array([0, 500]))
    assert x.dtype == np.float32 and x.shape == (2, 6)
    assert (x[:, :3] == np.arange(6.0).reshape(2, 3)).all() and (x[:, 3:5] == 1).all()
    assert list(x[:, 5]) == [0.0, 0.5]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from robust_rl.agents import load_agent
    from robust_rl.train.fault_adversary import train_fault_adversary

    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    out = tmp_path_factory.mktemp("fault") / "adv"
    train_fault_adversary(victim, LL, fault="drop", budget=1, actuators=[0], out=out, timesteps=1024, n_envs=2,
                          checkpoints=2, select_episodes=1, seed=3, ppo_kwargs={"n_steps": 256, "batch_size": 128})
    return victim, out


def test_the_trained_trigger_folder_and_its_selection(trained):
    _, out = trained
    card = json.loads((out / "card.json").read_text())
    assert card["kind"] == "robust_rl.fault_adversary" and card["fault"]["actuators"] == [0]
    paths = [c["path"] for c in card["checkpoints"]]
    assert paths[0] == "checkpoints/step_0" and len(paths) == 3
    scores = card["selection"]["victim_return_on_training_seeds"]
    assert set(scores) == set(paths) and scores[card["selection"]["chosen"]] == min(scores.values())
    start = load_fault_trigger(out / "checkpoints" / "step_0")
    x = fault_observation(np.zeros((3, 8)), np.zeros((3, 2)), np.array([0, 10, 999]))
    assert np.allclose(start.forward(x)[:, 0], -1.4)  # the start never fires: zero output weights, bias −1.4


def test_the_evaluator_replays_the_training_mdp(trained):
    """The learned attack in ``evaluate`` gives the return the trigger's own MDP gives on the same episode seed."""
    from robust_rl.train.fault_adversary import FaultOnsetEnv

    victim, out = trained
    attack = build_kind_attack(load_threat("faults"), "learned", budget=1, env_id=LL, fault="drop", adversary=out,
                               victim=victim)
    result = evaluate(victim, LL, attack, episodes=1, seed=11)
    trigger = load_fault_trigger(out)
    env = FaultOnsetEnv(LL, victim, fault="drop", budget=1, actuators=[0])
    x, _ = env.reset(options={"episode_seed": int(result.records[0]["seed"])})
    total, done = 0.0, False
    while not done:
        x, r, term, trunc, _ = env.step(np.clip(trigger.forward(x[None])[0], -1.0, 1.0))
        total -= r
        done = term or trunc
    env.close()
    assert total == pytest.approx(float(result.returns[0]), abs=1e-9)


def test_the_cli_plays_a_trained_trigger_and_checks_what_it_was_trained_for(trained, tmp_path, capsys):
    from robust_rl.cli import main

    victim, out = trained
    base = ["attack", "--agent", "zoo:ppo-LunarLanderContinuous-v3", "--env", LL, "--threat", "faults",
            "--attack", "learned", "--adversary", str(out), "--episodes", "1", "--seed", "2", "--no-progress"]
    path = tmp_path / "r.json"
    assert main([*base, "--fault", "drop", "--budget", "1", "--json", str(path)]) == 0
    attack = build_kind_attack(load_threat("faults"), "learned", budget=1, env_id=LL, fault="drop", adversary=out,
                               victim=victim, seed=2)
    want = evaluate(victim, LL, attack, episodes=1, seed=2)
    assert [e["return"] for e in json.loads(path.read_text())["episodes"]] == [float(r) for r in want.returns]
    capsys.readouterr()
    assert main([*base, "--fault", "delay", "--budget", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trained for fault 'drop'" in err[0]


def test_a_hostile_trigger_folder_is_refused_unrun(trained, tmp_path):
    import shutil

    _, out = trained
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    ran = tmp_path / "ran"

    class Boom:
        def __reduce__(self):
            return (open, (str(ran), "w"))

    with zipfile.ZipFile(bad / "adversary.zip", "w") as z:
        z.writestr("policy.pth", pickle.dumps({"w": Boom()}))
    with pytest.raises(UserError, match="weights_only"):
        load_fault_trigger(bad)
    assert not ran.exists()
    (bad / "card.json").write_text(json.dumps({"kind": "robust_rl.takeover_adversary"}))
    with pytest.raises(UserError, match="not a fault-adversary card"):
        load_fault_trigger(bad)


def test_with_the_universal_fallback_the_untrained_trigger_is_the_universal_fault(tmp_path):
    """actuators from the universal search: the card's latest is its onset, and the start checkpoint (which never
    fires by itself) plays exactly the universal fault on the same seeds."""
    from robust_rl.agents import load_agent
    from robust_rl.train.fault_adversary import train_fault_adversary

    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    out = train_fault_adversary(victim, LL, fault="drop", budget=1, out=tmp_path / "adv", timesteps=256, n_envs=1,
                                checkpoints=1, select_episodes=1, seed=0, onsets=[0, 40],
                                ppo_kwargs={"n_steps": 128, "batch_size": 64})
    card = json.loads((out / "card.json").read_text())
    uni = card["fault"]["universal"]
    assert card["fault"]["latest"] == uni["onset"] and card["fault"]["actuators"] == uni["actuators"]
    start = TriggeredFault.from_budget(fault="drop", budget=1, actuators=uni["actuators"], seed=0)
    start.trigger, start.latest = load_fault_trigger(out / "checkpoints" / "step_0"), card["fault"]["latest"]
    fixed = FaultAttack.from_budget(fault="drop", budget=1, actuators=uni["actuators"], onset=uni["onset"], seed=0)
    a = evaluate(victim, LL, start, episodes=2, seed=7)
    b = evaluate(victim, LL, fixed, episodes=2, seed=7)
    assert np.array_equal(a.returns, b.returns)
