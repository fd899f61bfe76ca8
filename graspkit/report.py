"""The demo's one-page HTML report: numbers, plots and links to every file it made.

Plain HTML with relative links, so the folder can be zipped and opened anywhere; no
JavaScript, no network. Values are escaped.
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;max-width:1100px;
color:#1d232a;line-height:1.45;padding:0 1rem}
h1{margin-bottom:.2rem} .sub{color:#5b6670;margin-top:0}
section{border:1px solid #dfe3e8;border-radius:10px;padding:1rem 1.2rem;margin:1.2rem 0}
h2{margin:.2rem 0 .6rem;font-size:1.2rem}
table{border-collapse:collapse;margin:.4rem 0} td,th{padding:.25rem .7rem;border-bottom:1px solid #eef0f3;text-align:left}
th{color:#5b6670;font-weight:600} td.num{text-align:right;font-variant-numeric:tabular-nums}
.imgs{display:flex;flex-wrap:wrap;gap:1rem} figure{margin:0;max-width:520px}
figure img{max-width:100%;border:1px solid #dfe3e8;border-radius:6px} figcaption{color:#5b6670;font-size:.9rem}
.headline{display:flex;gap:1rem;flex-wrap:wrap} .card{background:#f5f7fa;border-radius:10px;padding:.8rem 1rem;min-width:170px}
.card b{display:block;font-size:1.6rem} .ok{color:#137333} .bad{color:#b3261e}
code{background:#f1f3f5;padding:.05rem .3rem;border-radius:4px} ul.files{columns:2;font-size:.9rem}
"""


@dataclass
class ReportSection:
    title: str
    rows: dict = field(default_factory=dict)
    images: list[tuple[str, str]] = field(default_factory=list)  # (path, caption)
    files: list[str] = field(default_factory=list)
    note: str = ""


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _rel(path: str | Path, root: Path) -> str:
    try:
        return os.path.relpath(Path(path).resolve(), root.resolve())
    except ValueError:
        return str(path)


def write_report(
    out_path: Path,
    title: str,
    subtitle: str,
    headline: Sequence[tuple[str, str, bool | None]],
    sections: Sequence[ReportSection],
    commands: Sequence[str] = (),
) -> Path:
    """Write the report; ``headline`` holds (label, value, good?) cards shown on top."""
    root = out_path.parent
    e = html.escape
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1><p class='sub'>{e(subtitle)}</p>",
        "<div class='headline'>",
    ]
    for label, value, good in headline:
        cls = "" if good is None else (" class='ok'" if good else " class='bad'")
        parts.append(f"<div class='card'><span>{e(label)}</span><b{cls}>{e(value)}</b></div>")
    parts.append("</div>")
    for sec in sections:
        parts.append(f"<section><h2>{e(sec.title)}</h2>")
        if sec.note:
            parts.append(f"<p>{e(sec.note)}</p>")
        if sec.rows:
            parts.append("<table>")
            for k, v in sec.rows.items():
                num = isinstance(v, (int, float))
                parts.append(f"<tr><th>{e(str(k))}</th><td{' class=num' if num else ''}>{e(_fmt(v))}</td></tr>")
            parts.append("</table>")
        if sec.images:
            parts.append("<div class='imgs'>")
            for path, cap in sec.images:
                rel = e(_rel(path, root))
                parts.append(f"<figure><a href='{rel}'><img src='{rel}' alt='{e(cap)}'></a><figcaption>{e(cap)}</figcaption></figure>")
            parts.append("</div>")
        if sec.files:
            parts.append("<details><summary>files</summary><ul class='files'>")
            for f in sec.files:
                rel = e(_rel(f, root))
                parts.append(f"<li><a href='{rel}'>{rel}</a></li>")
            parts.append("</ul></details>")
        parts.append("</section>")
    if commands:
        parts.append("<section><h2>Look further</h2><ul>")
        parts.extend(f"<li><code>{e(c)}</code></li>" for c in commands)
        parts.append("</ul></section>")
    parts.append("</body></html>")
    out_path.write_text("\n".join(parts), encoding="utf-8")
    return out_path
