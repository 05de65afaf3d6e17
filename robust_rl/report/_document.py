"""A report as a list of blocks, rendered to Markdown and to self-contained HTML.

Blocks: ``("h", level, text)``, ``("p", text)``, ``("note", text)``, ``("ul", [items])``, ``("table", DataFrame)``,
``("img", file_name, png_bytes, caption)``. Text may use ``**bold**`` and `` `code` `` (both renderers).
Markdown links images as ``figures/<file_name>``; HTML embeds them as base64 ``data:`` URIs (GIF when the name
ends in .gif, else PNG).
"""

from __future__ import annotations

import base64
import html
import io
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from robust_rl.errors import UserError

__all__ = ["Document"]

_CSS = ("body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222;"
        "line-height:1.45}table{border-collapse:collapse;font-size:13px;margin:.4em 0 1.4em}th,td{border:1px solid "
        "#ccc;padding:3px 7px;text-align:right}th{background:#eef}td:first-child,th:first-child{text-align:left}"
        "img{max-width:100%;border:1px solid #eee}code{background:#f4f4f4;padding:0 3px}.note{color:#8a4b00}"
        "h2{border-bottom:1px solid #ccc}")


def _inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)


def _cell_text(value: Any) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "—"
    return str(value)


def _strings(df: pd.DataFrame) -> pd.DataFrame:
    """Every cell as text, NaN/None as "—" (pandas 3's astype(str) keeps NaN as a float)."""
    return df.map(_cell_text).astype(object)


def _markdown(blocks: list[tuple]) -> str:
    parts = []
    for kind, *a in blocks:
        if kind == "h":
            parts.append(f"{'#' * a[0]} {a[1]}")
        elif kind == "p":
            parts.append(a[0])
        elif kind == "note":
            parts.append(f"> **Note:** {a[0]}")
        elif kind == "ul":
            parts.append("\n".join(f"- {item}" for item in a[0]))
        elif kind == "table":
            df = _strings(a[0]).apply(lambda s: s.str.replace("|", "\\|"))
            lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * df.shape[1]]
            parts.append("\n".join(lines + ["| " + " | ".join(row) + " |" for row in df.to_numpy().tolist()]))
        elif kind == "img":
            parts.append(f"![{a[2]}](figures/{a[0]})\n\n*{a[2]}*")
    return "\n\n".join(parts) + "\n"


def _html(blocks: list[tuple], title: str) -> str:
    parts = [f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body>"]
    for kind, *a in blocks:
        if kind == "h":
            parts.append(f"<h{a[0]}>{_inline(a[1])}</h{a[0]}>")
        elif kind in ("p", "note"):
            parts.append(f"<p class='{kind}'>{'<b>Note:</b> ' if kind == 'note' else ''}{_inline(a[0])}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in a[0]) + "</ul>")
        elif kind == "table":
            parts.append(a[0].to_html(index=False, border=0, escape=True))
        elif kind == "img":
            data = base64.b64encode(a[1]).decode("ascii")
            mime = "image/gif" if a[0].endswith(".gif") else "image/png"
            parts.append(f"<figure><img alt='{html.escape(a[2])}' src='data:{mime};base64,{data}'>"
                         f"<figcaption>{_inline(a[2])}</figcaption></figure>")
    return "\n".join(parts) + "\n</body></html>\n"


@dataclass
class Document:
    """The report as a list of blocks (rendered by :meth:`markdown` / :meth:`html`) plus its figures' PNG bytes."""

    blocks: list[tuple] = field(default_factory=list)
    figs: dict[str, bytes] = field(default_factory=dict)
    tables: dict[str, list[pd.DataFrame]] = field(default_factory=dict)

    def add(self, kind: str, *args: Any) -> None:
        self.blocks.append((kind, *args))

    def figure(self, name: str, caption: str, make: Callable[[], Any]) -> None:
        """Render ``make()`` to PNG; a ValueError (missing data) becomes a note instead of a figure."""
        try:
            fig = make()
        except UserError as e:
            self.add("note", f"Figure skipped ({caption.split(';')[0]}): {e}")
            return
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        self.figs[name] = buf.getvalue()
        self.add("img", name, self.figs[name], caption)

    def markdown(self) -> str:
        return _markdown(self.blocks)

    def html(self, title: str) -> str:
        return _html(self.blocks, title)
