"""Video frames of an attack: two env images side by side, δ_t per actuator as bars below each, and text.

Pure numpy for the images and the bars (vectorised over the panel, no loop over pixels); Pillow (a dependency
of imageio and matplotlib) only draws the text. Shapes: env images (h, w, 3) uint8; δ (d,) in env action units.

Bar geometry (what the tests check): the bar panel is ``PANEL_H`` rows; its zero line is row ``BAR_MID``; a bar
for δ_i rises ``bar_pixels(δ_i, scale)`` rows above the zero line (δ_i > 0, ``POS_COLOR``) or falls that many
below it (δ_i < 0, ``NEG_COLOR``), where ``scale`` is a full bar (``BAR_HALF`` rows): by default the attack's
budget, which no single step's |δ_t,i| can exceed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

PANEL_H = 64
LABEL_H = 12
BAR_HALF = (PANEL_H - LABEL_H - 6) // 2  # 23 rows: a full bar
BAR_MID = 3 + BAR_HALF  # zero line of the bars, a row of its own
SEP = 4  # columns between the two halves
BG = np.array([24, 24, 28], np.uint8)
AXIS = np.array([110, 110, 110], np.uint8)
POS_COLOR = np.array([235, 70, 60], np.uint8)
NEG_COLOR = np.array([70, 140, 235], np.uint8)
SEP_COLOR = np.array([255, 255, 255], np.uint8)


def even_size(height: int, width: int, target: int) -> tuple[int, int]:
    """(h, w) of an image scaled to ``target`` rows (rounded to even numbers, as video codecs need)."""
    h = max(2, 2 * round(target / 2))
    return h, max(2, 2 * round(width * h / height / 2))


def resize(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``img`` (h, w, 3) uint8 resized to ``shape`` (rows, cols); unchanged if it has that shape already."""
    img = np.asarray(img)[..., :3]
    if img.shape[:2] == tuple(shape):
        return np.ascontiguousarray(img, dtype=np.uint8)
    from PIL import Image

    im = Image.fromarray(img.astype(np.uint8))
    factor = min(img.shape[0] // shape[0], img.shape[1] // shape[1])
    if factor > 1:  # block average first: several times cheaper than filtering the full image
        im = im.reduce(factor)
    if im.size != (shape[1], shape[0]):
        im = im.resize((shape[1], shape[0]), Image.BILINEAR)
    return np.asarray(im)


def bar_pixels(delta: np.ndarray, scale: float) -> np.ndarray:
    """Signed bar heights in rows: round(|δ_i| / scale · BAR_HALF), at most BAR_HALF, with δ_i's sign."""
    delta = np.asarray(delta, np.float64)
    frac = np.clip(np.abs(delta) / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(delta)
    return (np.sign(delta) * np.rint(frac * BAR_HALF)).astype(np.int64)


def bar_slots(width: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """(first column, last column + 1) of each of the ``d`` bars in a panel ``width`` wide."""
    slot = width / d
    bar = max(1.0, min(40.0, 0.6 * slot))
    centre = (np.arange(d) + 0.5) * slot
    lo = np.floor(centre - bar / 2).astype(np.int64)
    return lo, np.maximum(lo + 1, np.floor(centre + bar / 2).astype(np.int64))


def bar_panel(delta: np.ndarray, scale: float, width: int) -> np.ndarray:
    """The (PANEL_H, width, 3) bar panel of one step's δ (labels are drawn later, with the text)."""
    d = int(np.asarray(delta).size)
    panel = np.empty((PANEL_H, width, 3), np.uint8)
    panel[:] = BG
    panel[BAR_MID] = AXIS
    if d == 0:
        return panel
    heights = bar_pixels(np.asarray(delta).reshape(-1), scale)
    lo, hi = bar_slots(width, d)
    owner = np.full(width, -1)
    for i in range(d):  # d actuators, not pixels
        owner[lo[i]:hi[i]] = i
    h = np.where(owner >= 0, heights[np.maximum(owner, 0)], 0)  # per column
    rows = np.arange(PANEL_H)[:, None]
    up = (rows >= BAR_MID - h[None, :]) & (rows < BAR_MID) & (h[None, :] > 0)
    down = (rows > BAR_MID) & (rows <= BAR_MID - h[None, :]) & (h[None, :] < 0)
    panel[up] = POS_COLOR
    panel[down] = NEG_COLOR
    return panel


def _font(size: int = 11):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font, one size
        return ImageFont.load_default()


class FramePainter:
    """Composes the side-by-side frames of one video. The fixed text (titles, actuator names, the bar scale) is
    drawn once and stamped into every frame; only the two status lines are drawn per frame."""

    def __init__(self, image_shape: tuple[int, int], d: int, scale: float, *, names: Sequence[str] | None = None,
                 titles: tuple[str, str] = ("nominal", "attacked"), scale_text: str = ""):
        self.h, self.w = image_shape
        self.d, self.scale = int(d), float(scale)
        self.names = list(names) if names is not None and len(names) == d else [str(i) for i in range(d)]
        self.font = _font(11)
        self.width = 2 * self.w + SEP
        self.height = self.h + PANEL_H
        self._static = self._static_text(titles, scale_text)

    def _static_text(self, titles, scale_text):
        from PIL import Image, ImageDraw

        im = Image.new("RGBA", (self.width, self.height), (0, 0, 0, 0))
        draw = ImageDraw.Draw(im)
        lo, hi = bar_slots(self.w, max(self.d, 1))
        limit = max(1, int((self.w / max(self.d, 1)) // 6))
        white, black = (255, 255, 255, 255), (0, 0, 0, 255)
        for x0, title in ((0, titles[0]), (self.w + SEP, titles[1])):
            draw.text((x0 + 4, 2), title, fill=white, font=self.font, stroke_width=1, stroke_fill=black)
            for i, name in enumerate(self.names):
                draw.text((x0 + (lo[i] + hi[i]) / 2, self.height - 1), name[:limit], fill=(200, 200, 200, 255),
                          font=self.font, anchor="mb")
            if scale_text:
                draw.text((x0 + self.w - 4, self.h - 3), scale_text, fill=white, font=self.font, anchor="rd",
                          stroke_width=1, stroke_fill=black)
        rgba = np.asarray(im)
        where = np.nonzero(rgba[..., 3] > 127)
        return where, rgba[..., :3][where]

    def frame(self, left: np.ndarray, right: np.ndarray, left_delta: np.ndarray, right_delta: np.ndarray,
              left_text: str = "", right_text: str = "") -> np.ndarray:
        """One (height, width, 3) uint8 frame: left | right images over their bar panels, with text."""
        out = np.empty((self.height, self.width, 3), np.uint8)
        out[:, self.w:self.w + SEP] = SEP_COLOR
        for x0, img, delta, text in ((0, left, left_delta, left_text), (self.w + SEP, right, right_delta, right_text)):
            out[:self.h, x0:x0 + self.w] = resize(img, (self.h, self.w))
            out[self.h:, x0:x0 + self.w] = bar_panel(delta, self.scale, self.w)
            if text:
                self._status(out, x0, text)
        where, rgb = self._static
        out[where] = rgb
        return out

    def _status(self, out: np.ndarray, x0: int, text: str) -> None:
        """``text`` in white on a darkened strip, rows 15 to 28 of the half starting at column ``x0``."""
        from PIL import Image, ImageDraw

        rows = min(14, self.h - 15)
        if rows <= 0:
            return
        im = Image.new("L", (self.w, rows), 0)
        ImageDraw.Draw(im).text((4, 0), text, fill=255, font=self.font)
        mask = np.asarray(im) > 100
        strip = out[15:15 + rows, x0:x0 + self.w]
        cols = np.nonzero(mask.any(0))[0]
        if cols.size:
            strip[:, : cols[-1] + 4] //= 2
        strip[mask] = 255
