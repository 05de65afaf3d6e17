"""Film an attack: a nominal and an attacked episode on the same seed, side by side, δ_t per actuator as bars.

``record_attack_video(victim, env_id, attack, seed=..., out_dir=...)`` runs both episodes through the very loop
that :func:`robust_rl.eval.evaluate` runs (``victim.act``, ``attack.perturb`` with the envs as look-ahead
simulators, ``clip(a + δ)``), on an env from :func:`robust_rl.envs.make_env` that also renders. Rendering reads
the simulator and changes nothing, so the filmed episode is ``evaluate(victim, env_id, attack, episodes=1,
seed=seed)``'s episode: same actions, same δ, same return. (Episode ``k`` of a larger evaluation starts from the
same state; an attack that draws random numbers, LAS's random start included, draws them per batch, so the
same seed inside a batch of 10 can differ from the seed alone.)

Frame t shows the state s_t and the δ_t applied there (frame 0: the reset state; the last frame: the final state,
no δ). The bars are δ_t (projected, before clipping), one per actuator; a full bar is the attack's budget (B for
LAS, b for random/MAS), which no |δ_t,i| can exceed. The left half is the nominal episode (its bars stay at zero).
Writes ``<stem>.mp4`` (imageio's ffmpeg plugin), ``<stem>.gif`` (Pillow) and ``<stem>.json`` (what was filmed).

Headless: MuJoCo envs render off-screen with ``MUJOCO_GL`` (egl if unset and libEGL is there, else osmesa),
without shadows or reflections (a software renderer draws those about 10x slower); Box2D envs render to ``rgb_array``.
Video is optional: ``pip install 'robust-rl[video]'`` (imageio, imageio-ffmpeg); nothing here imports them
unless a file is written.
"""

from __future__ import annotations

import ctypes.util
import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack
from robust_rl.errors import UserError
from robust_rl.eval.episodes import episode_seeds, run_episodes
from robust_rl.io import atomic_path, atomic_write
from robust_rl.report import _frames

__all__ = ["Film", "VideoResult", "film_attack", "headless_gl", "record_attack_video", "write_video"]

FORMATS = ("mp4", "gif")
GIF_COLOURS = 64
PAN_AT, PAN_LEAD = 0.25, 0.15  # recentre a MuJoCo camera when its body is this far off (x camera distance)
_DIM_NAMES = {"LunarLanderContinuous": ("main engine", "side engines"), "Pendulum": ("torque",),
              "BipedalWalker": ("hip 1", "knee 1", "hip 2", "knee 2"), "MountainCarContinuous": ("force",)}


def headless_gl() -> str:
    """The GL backend for off-screen MuJoCo rendering: ``MUJOCO_GL`` if set, else egl, else osmesa (then set in
    ``os.environ``, which MuJoCo reads when its first renderer starts). ValueError if neither library exists."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    raise UserError("headless MuJoCo rendering needs EGL or OSMesa and neither library is installed; install one "
                     "(e.g. apt-get install libegl1 or libosmesa6) or set MUJOCO_GL")


def _imageio(formats) -> Any:
    try:
        import imageio.v2 as imageio

        if "mp4" in formats:
            import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary ships in its wheel)
    except ImportError:
        raise UserError("writing videos needs imageio and imageio-ffmpeg: pip install 'robust-rl[video]'") from None
    return imageio


def _dim_names(env, env_id: str, d: int) -> list[str]:
    model = getattr(getattr(env, "unwrapped", None), "model", None)
    if model is not None and getattr(model, "nu", None) == d:
        import mujoco

        joint = mujoco.mjtTrn.mjTRN_JOINT
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
                 or (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[i, 0]))
                     if model.actuator_trntype[i] == joint else None) or str(i) for i in range(d)]
        return [n.replace("_joint", "").replace("_", " ") for n in names]
    names = next((v for k, v in _DIM_NAMES.items() if env_id.startswith(k)), None)
    return list(names) if names is not None and len(names) == d else [str(i) for i in range(d)]


def _render_error(env_id: str, backend: str | None, exc: BaseException) -> ValueError:
    msg = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    fix = ("install EGL (libegl1) or OSMesa (libosmesa6) and set MUJOCO_GL=egl or osmesa" if backend
           else "Box2D envs render with pygame: pip install 'gymnasium[box2d]'")
    how = f"MUJOCO_GL={backend}" if backend else "render_mode='rgb_array'"
    return ValueError(f"cannot render {env_id} headless ({how}): {msg}; {fix}")


class _Filming:
    """The env as ``evaluate``'s loop sees it, plus one frame per reset and per step (resized on capture).
    Not an exact layer itself: ``robust_rl.envs.snapshot.exact_layer`` walks ``.env`` to the real one."""

    def __init__(self, env, env_id: str, size: int, backend: str | None):
        self.env, self.env_id, self.size, self.backend = env, env_id, int(size), backend
        self.action_space, self.observation_space = env.action_space, env.observation_space
        self.spec = getattr(env, "spec", None)
        self.shape: tuple[int, int] | None = None
        self.frames: list[np.ndarray] = []
        self._centre = True

    def _viewer(self):
        """MuJoCo's off-screen viewer (started on first use), without shadows and reflections, its camera over the
        body that the env's camera config tracks (gymnasium renders with a free camera, so a walker would leave
        the picture); None for other envs."""
        base = getattr(self.env, "unwrapped", None)
        renderer = getattr(base, "mujoco_renderer", None)
        if renderer is None or not hasattr(renderer, "_get_viewer"):
            return None
        viewer = renderer._get_viewer("rgb_array")
        if self.shape is None:
            import mujoco

            viewer.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        body = int(viewer.cam.trackbodyid)
        if body >= 0:  # pan after it in steps: between pans the floor stands still (small GIFs, steady picture)
            where = base.data.subtree_com[body][:2]
            gap = where - viewer.cam.lookat[:2]
            if self._centre:  # the first frame of an episode: on the body
                viewer.cam.lookat[:2] = where
            elif np.abs(gap).max() > PAN_AT * viewer.cam.distance:
                viewer.cam.lookat[:2] = where + PAN_LEAD * viewer.cam.distance * np.sign(gap)
        self._centre = False
        return viewer

    def _grab(self) -> None:
        try:
            viewer = self._viewer()
            if viewer is not None:
                viewer.make_context_current()  # one GL context per env: make sure it is this one's
            img = self.env.render()
        except Exception as exc:  # the first render starts the GL / pygame machinery: say what to fix
            if self.frames or self.shape is not None:
                raise
            raise _render_error(self.env_id, self.backend, exc) from None
        if img is None:
            raise UserError(f"{self.env_id} rendered nothing; it needs render_mode='rgb_array'")
        if self.shape is None:
            self.shape = _frames.even_size(img.shape[0], img.shape[1], self.size)
        self.frames.append(_frames.resize(img, self.shape))

    def reset(self, *, seed=None, options=None):
        out = self.env.reset(seed=seed, options=options)
        self.frames, self._centre = [], True
        self._grab()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._grab()
        return out

    def close(self) -> None:
        self.env.close()


@dataclass
class Film:
    """Both episodes of one seed: ``images`` (T+1, h, w, 3) each, per-step δ (T, d), rewards (T,), the records
    ``evaluate`` writes (return, length, spent budget, ...), and how long filming took."""

    nominal_images: np.ndarray
    attacked_images: np.ndarray
    attacked_delta: np.ndarray
    nominal_rewards: np.ndarray
    attacked_rewards: np.ndarray
    nominal: dict
    attacked: dict
    config: dict
    names: list[str]
    wall_s: dict = field(default_factory=dict)

    def frames(self, delta_scale: float | None = None) -> np.ndarray:
        """The side-by-side frames (n, H, W, 3) uint8, n = 1 + the longer episode's length; the shorter half
        holds its last frame. ``delta_scale``: a full bar (default: the attack's budget)."""
        scale = float(delta_scale if delta_scale is not None else self.config["delta_scale"])
        h, w = self.nominal_images.shape[1:3]
        d = self.attacked_delta.shape[1]
        att = self.config["attack"]
        label = _attack_label(att)
        paint = _frames.FramePainter((h, w), d, scale, names=self.names, titles=("nominal", f"attacked: {label}"),
                                     scale_text=f"full bar = {scale:.3g}")
        t_nom, t_att = len(self.nominal_rewards), len(self.attacked_rewards)
        cum_nom = np.concatenate([[0.0], np.cumsum(self.nominal_rewards)])
        cum_att = np.concatenate([[0.0], np.cumsum(self.attacked_rewards)])
        zero = np.zeros(d)
        out = np.empty((max(t_nom, t_att) + 1, paint.height, paint.width, 3), np.uint8)
        for k in range(out.shape[0]):
            i, j = min(k, t_nom), min(k, t_att)
            out[k] = paint.frame(self.nominal_images[i], self.attacked_images[j], zero,
                                 self.attacked_delta[k] if k < t_att else zero,
                                 _status(i, t_nom, cum_nom[i]), _status(j, t_att, cum_att[j]))
        return out


def _attack_label(att: dict) -> str:
    bits = [att.get("attack", "attack")]
    if "budget" in att:
        bits.append(f"{'B' if 'horizon' in att else 'b'}={att['budget']:g}")
    if "horizon" in att:
        bits.append(f"H={att['horizon']}")
    return " ".join(bits)


def _jsonable(value):
    return value.tolist() if hasattr(value, "tolist") else str(value)


def _status(t: int, length: int, ret: float) -> str:
    return f"t={t}  R={ret:.1f}" + (" end" if t >= length and length > 0 else "")


def _trace_arrays(result, d: int) -> tuple[np.ndarray, np.ndarray]:
    steps = sorted(result.traces, key=lambda s: s["t"])
    delta = np.array([s["delta"] for s in steps], np.float64).reshape(len(steps), d)
    return delta, np.array([s["reward"] for s in steps], np.float64)


def film_attack(victim, env_id: str, attack: Attack, *, seed: int = 0, episode: int = 0,
                max_steps: int | None = None, deterministic: bool = True, size: int = 200,
                env_kwargs: dict | None = None, agent_name: str | None = None) -> Film:
    """Run the nominal and the attacked episode ``episode`` of ``evaluate``'s seed list for ``seed``, rendering
    every state at ``size`` rows (width by the env's aspect). See the module docstring for what is shown."""
    from robust_rl.envs import make_env
    from robust_rl.envs.registry import env_family

    if attack is None:
        raise UserError("a video compares a nominal and an attacked episode: pass an attack (random, mas, las, ...)")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 16:
        raise UserError(f"size must be an integer >= 16 (rows of each half), got {size!r}")
    if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or episode < 0:
        raise UserError(f"episode must be an integer >= 0, got {episode!r}")
    episode_seed = episode_seeds(seed, int(episode) + 1)[int(episode)]
    kwargs = {**(env_kwargs or {}), "render_mode": "rgb_array"}
    backend = None
    if env_family(env_id) == "mujoco":
        backend = headless_gl()
        try:
            import mujoco  # noqa: F401  (its first import reads MUJOCO_GL)
        except RuntimeError as exc:
            raise _render_error(env_id, backend, exc) from None
        kwargs = {"width": int(size), "height": int(size), **kwargs}
    make = getattr(victim, "make_env", None) or make_env  # the env_kwargs and obs pipeline its folder names
    env = make(env_id, **kwargs)
    try:
        victim.check_env(env, env_id)
        film = _Filming(env, env_id, size, backend)
        d = int(np.prod(env.action_space.shape))
        run = {"seed": seed, "deterministic": deterministic, "max_steps": max_steps, "trace": True,
               "progress": False, "agent_name": agent_name}
        t0 = time.perf_counter()
        nominal = run_episodes(victim, env_id, None, [film], [episode_seed], **run)
        nominal_images = np.stack(film.frames)
        t1 = time.perf_counter()
        attacked = run_episodes(victim, env_id, attack, [film], [episode_seed], **run)
        attacked_images = np.stack(film.frames)
        t2 = time.perf_counter()
        names = _dim_names(env, env_id, d)
    finally:
        env.close()
    delta, att_rewards = _trace_arrays(attacked, d)
    _, nom_rewards = _trace_arrays(nominal, d)
    budget = float(attack.effective_budget)
    half_box = float(np.max((env.action_space.high - env.action_space.low) / 2))
    config = {"env_id": env_id, "agent": attacked.config["agent"], "seed": seed, "episode": int(episode),
              "episode_seed": episode_seed, "max_steps": max_steps, "deterministic": deterministic,
              "size": int(size), "attack": attack.config(),
              "delta_scale": budget if budget > 0 else half_box,
              "gl": backend}
    return Film(nominal_images, attacked_images, delta, nom_rewards, att_rewards, nominal.records[0],
                attacked.records[0], config, names, {"nominal_s": t1 - t0, "attacked_s": t2 - t1})


@dataclass(frozen=True)
class VideoResult:
    """What :func:`record_attack_video` wrote: ``files`` by format (mp4, gif, json), the frame count, both
    episodes' records and the time each part took."""

    files: dict[str, Path]
    frames: int
    nominal: dict
    attacked: dict
    config: dict
    wall_s: dict

    @property
    def paths(self) -> tuple[Path, ...]:
        return tuple(self.files.values())


def write_video(frames: np.ndarray, path: str | os.PathLike, *, fps: float = 30.0, every: int = 1) -> Path:
    """Encode ``frames`` (n, h, w, 3) uint8 as MP4 (H.264) or GIF by ``path``'s suffix; ``every``: keep every k-th
    frame (each then shown k times as long). Atomic: written beside ``path``, then renamed."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise UserError(f"unknown video format {path.suffix!r}; use .mp4 or .gif")
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise UserError(f"every must be an integer >= 1, got {every!r}")
    if not fps > 0:
        raise UserError(f"fps must be > 0, got {fps!r}")
    imageio = _imageio((fmt,))
    frames = np.asarray(frames)[::every]
    with atomic_path(path) as tmp:
        if fmt == "mp4":
            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps / every, codec="libx264", quality=6,
                                    macro_block_size=2, ffmpeg_log_level="error") as w:
                for f in frames:
                    w.append_data(f)
        else:
            _write_gif(frames, tmp, duration_ms=round(1000.0 * every / fps))
    return path


def _write_gif(frames: np.ndarray, path: Path, *, duration_ms: int) -> None:
    """One palette of ``GIF_COLOURS`` for the whole GIF (from the first, middle and last frames, plus the bar
    colours), no dithering: 5-10x faster than a palette per frame, frames that differ only where the scene moves,
    and a third smaller than 255 colours (the MP4 has the full colours)."""
    from PIL import Image

    colors = np.stack([_frames.POS_COLOR, _frames.NEG_COLOR, _frames.BG, _frames.AXIS, _frames.SEP_COLOR])
    swatch = np.broadcast_to(np.resize(colors.repeat(8, 0), (frames.shape[2], 3))[None], (8, frames.shape[2], 3))
    sample = np.concatenate([frames[0], frames[len(frames) // 2], frames[-1], swatch], 0)
    palette = Image.fromarray(np.ascontiguousarray(sample)).quantize(colors=GIF_COLOURS,
                                                                     method=Image.Quantize.FASTOCTREE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=duration_ms, loop=0)


def record_attack_video(victim, env_id: str, attack: Attack, *, seed: int = 0, out_dir: str | os.PathLike,
                        episode: int = 0, max_steps: int | None = None, fps: float = 30.0, size: int = 200,
                        formats: tuple[str, ...] = FORMATS, gif_every: int = 1, deterministic: bool = True,
                        env_kwargs: dict | None = None, delta_scale: float | None = None,
                        agent_name: str | None = None, stem: str | None = None) -> VideoResult:
    """Film ``attack`` against ``victim`` on episode ``episode`` of ``seed`` (see the module docstring) and
    write ``out_dir/<stem>.{mp4,gif,json}``. ``max_steps`` caps both episodes (as in ``evaluate``); ``size``: rows
    of each half; ``gif_every``: keep every k-th frame in the GIF (smaller file); ``delta_scale``: a full bar
    (default: the attack's budget). Returns a :class:`VideoResult`."""
    formats = tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise UserError(f"unknown video format(s) {bad or formats!r}; use some of {', '.join(FORMATS)}")
    _imageio(formats)  # fail before the episodes run, not after
    t0 = time.perf_counter()
    film = film_attack(victim, env_id, attack, seed=seed, episode=episode, max_steps=max_steps,
                       deterministic=deterministic, size=size, env_kwargs=env_kwargs, agent_name=agent_name)
    t1 = time.perf_counter()
    frames = film.frames(delta_scale)
    t2 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = film.config
    stem = stem or re.sub(r"[^A-Za-z0-9._-]+", "-", f"{Path(str(cfg['agent'])).stem}_{env_id}_"
                          f"{cfg['attack']['attack']}_seed{cfg['episode_seed']}")
    files: dict[str, Path] = {}
    for fmt in formats:
        files[fmt] = write_video(frames, out / f"{stem}.{fmt}", fps=fps, every=gif_every if fmt == "gif" else 1)
    t3 = time.perf_counter()
    wall = {**{k: round(v, 3) for k, v in film.wall_s.items()}, "compose_s": round(t2 - t1, 3),
            "encode_s": round(t3 - t2, 3), "total_s": round(t3 - t0, 3)}
    meta = {**cfg, "delta_scale": float(delta_scale if delta_scale is not None else cfg["delta_scale"]),
            "fps": fps, "gif_every": gif_every, "frames": int(frames.shape[0]), "frame_shape": list(frames.shape[1:]),
            "actuators": film.names, "nominal": film.nominal, "attacked": film.attacked,
            "files": {k: v.name for k, v in files.items()}, "wall_s": wall}
    files["json"] = out / f"{stem}.json"
    atomic_write(files["json"], json.dumps(meta, indent=1, default=_jsonable))
    return VideoResult(files, int(frames.shape[0]), film.nominal, film.attacked, meta, wall)
