"""The report as a document: blocks rendered to Markdown and to one self-contained HTML page,
and the number formats of its tables."""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mrslam.experiments.report_stats import _quantiles


def _f(v: float, digits: int = 3) -> str:
    if v is None or not np.isfinite(v):
        return "–"
    if v != 0 and abs(v) < 10 ** -digits:
        return f"{v:.1e}"
    return f"{v:.{digits}f}"


def _med_iqr(v: Sequence[float], digits: int = 3) -> str:
    lo, med, hi = _quantiles(v)
    if not np.isfinite(med):
        return "–"
    return f"{_f(med, digits)} ({_f(lo, digits)}–{_f(hi, digits)})"


def _pct(v: float) -> str:
    return "–" if not np.isfinite(v) else f"{100 * v:.3g} %"


def _T(t: Sequence[float] | None) -> str:
    if t is None:
        return "not printed"
    return f"({t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g})"


Block = tuple[Any, ...]


class Document:
    """A report as blocks, rendered to Markdown and to HTML."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Sequence[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def fig(self, name: str, caption: str) -> None:
        self.blocks.append(("fig", name, caption))

    def markdown(self) -> str:
        out: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out.append("#" * b[1] + " " + b[2])
            elif kind == "p":
                out.append(b[1])
            elif kind == "ul":
                out.append("\n".join(f"- {it}" for it in b[1]))
            elif kind == "table":
                header, rows = b[1], b[2]
                lines = ["| " + " | ".join(_md_cell(c) for c in header) + " |",
                         "|" + "|".join("---" for _ in header) + "|"]
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
                out.append("\n".join(lines))
            elif kind == "fig":
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, images: Mapping[str, bytes], title: str) -> str:
        body: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in b[1])
                            + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{_inline(c)}</th>" for c in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                               for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody>"
                            "</table>")
            elif kind == "fig":
                data = base64.b64encode(images[b[1]]).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(b[2])}" '
                            f'src="data:image/png;base64,{data}"><figcaption>'
                            f"{_inline(b[2])}</figcaption></figure>")
        css = ("body{font-family:Georgia,serif;max-width:1000px;margin:2em auto;padding:0 1em;"
               "color:#222;line-height:1.45}table{border-collapse:collapse;margin:1em 0;"
               "font-size:0.9em}th,td{border:1px solid #ccc;padding:0.25em 0.5em;"
               "text-align:left}th{background:#f3f3f3}img{max-width:100%}figure{margin:1em 0}"
               "figcaption{font-style:italic;font-size:0.9em}code{background:#f5f5f5;"
               "padding:0 0.2em}")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{css}</style></head><body>\n"
                + "\n".join(body) + "\n</body></html>\n")


def _md_cell(c: str) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _inline(text: str) -> str:
    t = html.escape(str(text), quote=False)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)
    return re.sub(r"(?<![*\w])\*([^*]+)\*(?![*\w])", r"<em>\1</em>", t)
