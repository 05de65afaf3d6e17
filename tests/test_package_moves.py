"""What the split into one-concern packages must not break: zips saved before the NAF learner moved to
``robust_rl.algos`` (every shipped DDQN zip names ``robust_rl.agents.naf_policy`` for its policy class), zips
saved after it, and the safe loader's old public name."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

import robust_rl.agents as agents
import robust_rl.security as security
from robust_rl.agents import guess_algo, load_agent
from robust_rl.algos import NAF
from robust_rl.security import load_untrusted

ENV = "LunarLanderContinuous-v3"
OLD_ZIP = Path(agents.__file__).parent / "zoo" / "ddqn-LunarLanderContinuous-v3" / "model.zip"


def _stored_policy_module(path: Path) -> str:
    with zipfile.ZipFile(path) as z:
        return json.loads(z.read("data"))["policy_class"]["__module__"]


def test_the_shipped_ddqn_zip_names_the_module_before_the_move():
    # the case the loaders below must handle; if the zoo is re-saved, this pin moves with it
    assert _stored_policy_module(OLD_ZIP) == "robust_rl.agents.naf_policy"


def test_a_zip_saved_before_the_move_loads_everywhere():
    assert guess_algo(OLD_ZIP) == "ddqn"
    model = NAF.load(OLD_ZIP, device="cpu")  # SB3's load would unpickle a class from a module that is gone
    obs = np.zeros((3, *model.observation_space.shape), dtype=np.float32)
    direct, _ = model.predict(obs, deterministic=True)
    trusted = load_agent(str(OLD_ZIP), algo="ddqn", env_id=ENV)
    untrusted = load_untrusted(OLD_ZIP, env_id=ENV, algo="ddqn")
    # the victims act through their own float64 forward pass: equal to SB3's float32 predict to rounding
    np.testing.assert_allclose(trusted.act(obs, deterministic=True), direct, rtol=0, atol=1e-6)
    np.testing.assert_allclose(untrusted.act(obs, deterministic=True), direct, rtol=0, atol=1e-6)


def test_a_zip_saved_now_names_the_new_module_and_loads(tmp_path):
    model = NAF.load(OLD_ZIP, device="cpu")
    path = tmp_path / "resaved.zip"
    model.save(path)
    assert _stored_policy_module(path) == "robust_rl.algos.naf_policy"
    assert guess_algo(path) == "ddqn"
    obs = np.ones((2, *model.observation_space.shape), dtype=np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    again = load_untrusted(path, env_id=ENV, algo="ddqn")
    np.testing.assert_allclose(again.act(obs, deterministic=True), expected, rtol=0, atol=1e-6)


def test_the_safe_loaders_old_names_still_resolve():
    assert agents.load_untrusted is security.load_untrusted
    assert agents.convert_stats is security.convert_stats
    with pytest.raises(AttributeError):
        agents.no_such_name  # noqa: B018
