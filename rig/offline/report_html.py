"""The HTML building blocks of rig's report pages: the one stylesheet, escaping, tables, cells and
embedded PNGs, so the run's page and the folder's summary look and escape alike."""
from __future__ import annotations

import base64
import html

CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1c1c1c;
       margin: 24px auto; max-width: 1200px; padding: 0 16px; background: #fff; }
h1 { font-size: 22px; margin: 0 0 6px; }
h2 { font-size: 17px; margin: 28px 0 8px; padding-bottom: 3px; border-bottom: 1px solid #ddd; }
h3 { font-size: 14px; margin: 14px 0 4px; }
.head { color: #555; margin: 0; }
.head td { padding: 1px 12px 1px 0; border: 0; }
table { border-collapse: collapse; margin: 6px 0; }
th, td { padding: 3px 10px; border: 1px solid #ddd; text-align: left; vertical-align: top; }
th { background: #f3f4f6; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, Menlo, Consolas, monospace; }
td.mono, code, pre { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: 12.5px; }
td.mono { word-break: break-all; max-width: 820px; }
pre { white-space: pre-wrap; word-break: break-all; margin: 4px 0; background: #f7f7f7; padding: 6px; }
img { display: block; max-width: 100%; height: auto; border: 1px solid #eee; margin: 6px 0; }
.verdict { border: 2px solid; padding: 8px 14px; margin: 12px 0; display: inline-block; }
.verdict.ok { color: #0f5f26; background: #eaf7ee; border-color: #4caf6a; }
.verdict.bad { color: #8a1010; background: #fdeeee; border-color: #d9534f; }
.verdict ul { margin: 4px 0 0; }
.missing { color: #8a4b00; background: #fff5e6; border: 1px solid #f0c890; padding: 8px 12px; display: inline-block; }
.caption { color: #555; font-size: 12.5px; margin: 2px 0 10px; }
.override { font-weight: 700; color: #0b5cad; }
tr.warning td { background: #fff8e6; }
tr.error td, tr.fatal td { background: #fdeeee; }
details summary { color: #555; cursor: pointer; font-size: 12px; }
ul.notes { margin: 4px 0; }
"""


def esc(value) -> str:
    return html.escape(str(value), quote=True)


def img(png: bytes, alt: str) -> str:
    return f'<img alt="{esc(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">'


def table(header: list[str], rows: list[list[str]], cls: str = "", row_classes: list[str] | None = None) -> str:
    """rows are already HTML (cells escaped by the caller); header is text; row_classes one per row."""
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    marks = [f' class="{esc(c)}"' if c else "" for c in row_classes] if row_classes else [""] * len(rows)
    body = "\n".join(f"<tr{mark}>" + "".join(row) + "</tr>" for mark, row in zip(marks, rows))
    return f'<table class="{esc(cls)}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>'


def td(text, cls: str = "", value=None) -> str:
    attrs = f' class="{esc(cls)}"' if cls else ""
    if value is not None:
        attrs += f' data-value="{esc(repr(float(value)))}"'
    return f"<td{attrs}>{esc(text)}</td>"


def missing(text: str) -> str:
    """A short note in place of a panel the log has nothing for."""
    return f'<p class="missing">{esc(text)}</p>'


def caption(text: str) -> str:
    return f'<p class="caption">{esc(text)}</p>'
