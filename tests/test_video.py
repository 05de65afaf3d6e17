"""Videos of an attack: frame geometry, the bars' pixel heights, identical halves at budget 0, the same episode
as ``evaluate``, files that decode to the expected frame count, the CLI and the report's worst-episode GIF."""

from __future__ import annotations

import ctypes.util
import json

import numpy as np
import pandas as pd
import pytest
import yaml

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import Attack
from robust_rl.eval import evaluate
from robust_rl.report import _frames as F
from robust_rl.report.video import film_attack, headless_gl, record_attack_video, write_video

LUNAR = "LunarLanderContinuous-v3"
imageio = pytest.importorskip("imageio.v2")


class ConstantAttack(Attack):
    """δ_t = ``delta`` at every step (within budget), for known bar heights."""

    name = "constant"

    def __init__(self, *, delta, budget: float):
        super().__init__(budget=budget)
        self.delta = np.asarray(delta, np.float64)

    def _perturb(self, victim, obs, actions, rows, sims):
        return np.broadcast_to(self.delta, actions.shape).copy()

    def _cap(self, rows):
        return np.full(rows.size, self.effective_budget)


def _victim(tiny_models, env_id=LUNAR):
    from robust_rl.agents import load_agent

    return load_agent(str(tiny_models("ppo", env_id)), "ppo")


def _coloured(panel_cols: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """Rows per column of a (rows, cols, 3) slice that have exactly ``colour``."""
    return (panel_cols == colour).all(-1).sum(0)


def test_bar_heights_follow_delta():
    panel = F.bar_panel(np.array([0.5, -0.25, 3.0, 0.0]), 1.0, 200)
    lo, hi = F.bar_slots(200, 4)
    up = _coloured(panel, F.POS_COLOR)
    down = _coloured(panel, F.NEG_COLOR)
    assert F.BAR_HALF == 23
    # 0.5 of a full bar = 11.5 rows -> 12; -0.25 -> 5.75 -> 6 rows below the zero line; 3x the scale is clipped
    assert set(up[lo[0]:hi[0]]) == {12} and set(down[lo[0]:hi[0]]) == {0}
    assert set(down[lo[1]:hi[1]]) == {6} and set(up[lo[1]:hi[1]]) == {0}
    assert set(up[lo[2]:hi[2]]) == {F.BAR_HALF}
    assert up[lo[3]:hi[3]].sum() == 0 and down[lo[3]:hi[3]].sum() == 0
    rows_up = np.nonzero((panel[:, lo[0]] == F.POS_COLOR).all(-1))[0]
    assert rows_up.tolist() == list(range(F.BAR_MID - 12, F.BAR_MID))  # rises from the zero line
    assert (panel[F.BAR_MID, :] == F.AXIS).all()
    np.testing.assert_array_equal(F.bar_pixels(np.array([0.5, -0.25]), 0.0), [0, 0])


def test_constant_attack_frames_shape_bars_and_same_episode_as_evaluate(tiny_models):
    victim = _victim(tiny_models)
    steps = 12
    film = film_attack(victim, LUNAR, ConstantAttack(delta=[0.5, -0.25], budget=1.0), seed=3, max_steps=steps,
                       size=100)
    assert film.nominal_images.shape == (steps + 1, 100, 150, 3)  # 600 x 400 rendered, scaled to 100 rows
    np.testing.assert_array_equal(film.attacked_delta, np.tile([0.5, -0.25], (steps, 1)))
    frames = film.frames()
    assert frames.shape == (steps + 1, 100 + F.PANEL_H, 2 * 150 + F.SEP, 3) and frames.dtype == np.uint8
    assert film.config["delta_scale"] == 1.0  # a full bar is the budget
    lo, hi = F.bar_slots(150, 2)
    x0 = 150 + F.SEP
    for k in (0, 5, steps - 1):
        right, left = frames[k, 100:, x0:x0 + 150], frames[k, 100:, :150]
        assert set(_coloured(right, F.POS_COLOR)[lo[0]:hi[0]]) == {12}
        assert set(_coloured(right, F.NEG_COLOR)[lo[1]:hi[1]]) == {6}
        assert _coloured(left, F.POS_COLOR).sum() == 0 and _coloured(left, F.NEG_COLOR).sum() == 0
    assert _coloured(frames[steps, 100:, x0:x0 + 150], F.POS_COLOR).sum() == 0  # final state: no δ
    # once δ acts the attacked lander moves differently; before the first step both halves show one state
    np.testing.assert_array_equal(film.nominal_images[0], film.attacked_images[0])
    assert not np.array_equal(film.nominal_images[-1], film.attacked_images[-1])
    # the filmed episodes are evaluate()'s episodes for this seed
    for attack, record in ((None, film.nominal), (ConstantAttack(delta=[0.5, -0.25], budget=1.0), film.attacked)):
        ref = evaluate(victim, LUNAR, attack, episodes=1, seed=3, max_steps=steps).records[0]
        assert record["return"] == ref["return"] and record["length"] == ref["length"] == steps
    np.testing.assert_allclose(film.attacked["mass"], [0.5 * steps, 0.25 * steps])


def test_budget_zero_gives_identical_halves(tiny_models):
    film = film_attack(_victim(tiny_models), LUNAR, make_attack("mas", budget=0.0), seed=1, max_steps=10, size=80)
    np.testing.assert_array_equal(film.nominal_images, film.attacked_images)
    assert film.nominal["return"] == film.attacked["return"]
    frames = film.frames()
    w = film.nominal_images.shape[2]
    below_title = slice(14, None)  # the titles ("nominal" / "attacked: ...") are the only difference
    np.testing.assert_array_equal(frames[:, below_title, :w], frames[:, below_title, w + F.SEP:])
    assert not np.array_equal(frames[:, :14, :w], frames[:, :14, w + F.SEP:])


def test_las_video_files_decode_to_the_frame_count(tiny_models, tmp_path):
    victim = _victim(tiny_models)
    las = make_attack("las", budget=1.0, horizon=3, steps=2)
    result = record_attack_video(victim, LUNAR, las, seed=0, out_dir=tmp_path, max_steps=15, size=64, gif_every=2)
    assert result.frames == 16 and set(result.files) == {"mp4", "gif", "json"}
    ref = evaluate(victim, LUNAR, make_attack("las", budget=1.0, horizon=3, steps=2), episodes=1, seed=0,
                   max_steps=15).records[0]
    assert result.attacked["return"] == ref["return"]  # LAS, look-ahead envs included: evaluate's own loop
    assert result.attacked["max_window_norm"] <= 1.0 + 1e-9
    mp4 = np.stack([f for f in imageio.get_reader(result.files["mp4"]).iter_data()])
    gif = np.asarray(imageio.mimread(result.files["gif"]))
    shape = (64 + F.PANEL_H, 2 * 96 + F.SEP)
    assert mp4.shape[:3] == (16, *shape) and gif.shape[:3] == (8, *shape)
    meta = json.loads(result.files["json"].read_text())
    assert meta["frames"] == 16 and meta["attacked"]["return"] == ref["return"]
    assert meta["actuators"] == ["main engine", "side engines"] and meta["attack"]["attack"] == "las"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # gymnasium's half-built viewer
def test_bad_inputs_are_one_line_value_errors(tiny_models, tmp_path, monkeypatch):
    victim = _victim(tiny_models)
    with pytest.raises(ValueError, match="pass an attack"):
        film_attack(victim, LUNAR, None)
    with pytest.raises(ValueError, match="unknown video format"):
        record_attack_video(victim, LUNAR, make_attack("mas", budget=0.1), out_dir=tmp_path, formats=("avi",))
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        write_video(np.zeros((2, 4, 4, 3), np.uint8), tmp_path / "x.webm")
    hopper = _victim(tiny_models, "Hopper-v5")
    monkeypatch.setenv("MUJOCO_GL", "nonsense")  # refused at the first render (or mujoco's import): one line
    with pytest.raises(ValueError, match=r"cannot render Hopper-v5 headless \(MUJOCO_GL=nonsense\).*libegl1"):
        film_attack(hopper, "Hopper-v5", make_attack("mas", budget=0.1), max_steps=2)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(ValueError, match="needs EGL or OSMesa"):
        headless_gl()


@pytest.mark.skipif(not (ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa")),
                    reason="no EGL or OSMesa library for headless MuJoCo")
def test_mujoco_renders_headless(tiny_models):
    film = film_attack(_victim(tiny_models, "Hopper-v5"), "Hopper-v5", make_attack("mas", budget=0.3), seed=0,
                       max_steps=3, size=48)
    assert film.nominal_images.shape == (4, 48, 48, 3)
    assert film.attacked_images.std() > 5  # a scene, not a blank buffer
    assert film.names == ["thigh", "leg", "foot"]


def test_cli_attack_video(tiny_models, tmp_path, capsys):
    from robust_rl.cli import main

    agent = str(tiny_models("ppo", LUNAR))
    out = tmp_path / "vid"
    code = main(["attack", "--agent", agent, "--algo", "ppo", "--env", LUNAR, "--attack", "mas", "--budget", "0.5",
                 "--episodes", "2", "--no-progress", "--json", str(tmp_path / "r.json"), "--video", str(out),
                 "--video-steps", "8"])
    assert code == 0
    meta = json.loads(next(out.glob("*.json")).read_text())
    records = json.loads((tmp_path / "r.json").read_text())["episodes"]
    worst = min(records, key=lambda r: r["return"])
    assert meta["episode_seed"] == worst["seed"] and meta["frames"] == 9 and len(list(out.glob("*.gif"))) == 1
    assert "video of episode" in capsys.readouterr().out
    assert main(["attack", "--agent", agent, "--env", LUNAR, "--attack", "none", "--video", str(out)]) == 2
    assert "--video films one attack" in capsys.readouterr().err


def test_report_embeds_the_worst_attacked_episode(tiny_models, tmp_path):
    from robust_rl.eval.sweep import sweep
    from robust_rl.report.report import report

    grid = tmp_path / "grid.yaml"
    grid.write_text(yaml.safe_dump({
        "name": "v", "agents": [{"agent": str(tiny_models("ppo", LUNAR)), "env": LUNAR, "name": "tiny"}],
        "attacks": ["none", "mas"], "spatial": ["l2"], "temporal": ["l2"], "budgets": [1.0], "horizons": [2],
        "episodes": 2, "seed": 0, "max_steps": 10}))
    out = sweep(grid, tmp_path / "sweep", progress=False)
    md = report(out, video=True, video_steps=6).read_text()
    gif = out / "report" / "figures" / "worst_episode_tiny__LunarLanderContinuous-v3.gif"
    assert f"](figures/{gif.name})" in md and len(imageio.mimread(gif)) == 4  # 7 frames, every 2nd kept
    assert "data:image/gif;base64," in (out / "report" / "report.html").read_text()
    meta = json.loads((out / "videos" / "worst_tiny__LunarLanderContinuous-v3.json").read_text())
    df = pd.read_csv(out / "results.csv")
    worst = df.loc[df["attack"] == "mas"].sort_values("return").iloc[0]
    assert meta["episode_seed"] == int(worst["seed"])
    assert f"episode seed {int(worst['seed'])}: return {worst['return']:.1f} in the sweep" in md
    assert f"The video shows its first 6 of {int(worst['length'])} steps." in md  # --video-steps 6 < 10
    kept = out / "videos" / "worst_tiny__LunarLanderContinuous-v3.json"
    stamp = kept.stat().st_mtime_ns
    report(out, video=True, video_steps=6)  # same cell, seed and settings: the filmed episode is reused
    assert kept.stat().st_mtime_ns == stamp



def test_no_video_no_imports(tiny_models, monkeypatch):
    """Without --video nothing of the video machinery is imported: with those modules made unimportable, an
    attack runs as before."""
    import sys

    from robust_rl.cli import main

    for name in ("imageio", "imageio.v2", "imageio_ffmpeg", "robust_rl.report.video", "robust_rl.report.video_report"):
        monkeypatch.setitem(sys.modules, name, None)  # any import of these now raises ImportError
    assert main(["attack", "--agent", str(tiny_models("ppo", LUNAR)), "--algo", "ppo", "--env", LUNAR, "--attack",
                 "mas", "--budget", "0.5", "--episodes", "1", "--no-progress"]) == 0
