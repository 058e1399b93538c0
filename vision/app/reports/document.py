"""A report as data, written as Markdown and as one self-contained HTML page.

A :class:`Report` is a title, an introduction and :class:`Section` s; a section has a one-sentence lede
(what is shown and how to read it) and blocks: paragraphs (:class:`Para`), tables (:class:`Table`),
figures (:class:`Figure`) and definition lists (:class:`Terms`). Text uses two inline marks, ```code```
and ``**bold**``, the same in both outputs. The HTML page embeds its images (base64 PNG), so the one file
can be mailed or archived; the Markdown links them relative to the report folder.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Para:
    text: str


@dataclass
class Table:
    header: list
    rows: list
    caption: str = ""


@dataclass
class Figure:
    path: str  # relative to the report folder
    alt: str
    caption: str = ""


@dataclass
class Terms:
    """Definitions, each ``(term, definition)``: placed where the terms are first used."""

    items: list


@dataclass
class Section:
    title: str
    lede: str
    blocks: list = field(default_factory=list)


@dataclass
class Report:
    title: str
    intro: str
    sections: list = field(default_factory=list)

    def to_markdown(self) -> str:
        out = [f"# {self.title}", "", self.intro, ""]
        for s in self.sections:
            out += [f"## {s.title}", "", s.lede, ""]
            for b in s.blocks:
                if isinstance(b, Para):
                    out += [b.text, ""]
                elif isinstance(b, Terms):
                    out += [f"- **{t}**: {d}" for t, d in b.items] + [""]
                elif isinstance(b, Table):
                    if b.caption:
                        out += [b.caption, ""]
                    out += ["| " + " | ".join(map(str, b.header)) + " |", "|" + "---|" * len(b.header)]
                    out += ["| " + " | ".join(map(str, r)) + " |" for r in b.rows] + [""]
                elif isinstance(b, Figure):
                    out += [f"![{b.alt}]({b.path})", ""] + ([f"*{b.caption}*", ""] if b.caption else [])
        return "\n".join(out)

    def to_html(self, base_dir) -> str:
        """The page, with every figure read from ``base_dir`` and embedded."""
        base = Path(base_dir)
        body = [f"<h1>{_inline(self.title)}</h1>", f"<p class=\"intro\">{_inline(self.intro)}</p>", "<nav><ul>"]
        body += [f"<li><a href=\"#s{k}\">{_inline(s.title)}</a></li>" for k, s in enumerate(self.sections)]
        body.append("</ul></nav>")
        for k, s in enumerate(self.sections):
            body += [f"<section id=\"s{k}\"><h2>{_inline(s.title)}</h2>", f"<p class=\"lede\">{_inline(s.lede)}</p>"]
            for b in s.blocks:
                if isinstance(b, Para):
                    body.append(f"<p>{_inline(b.text)}</p>")
                elif isinstance(b, Terms):
                    body.append("<dl>" + "".join(f"<dt>{_inline(t)}</dt><dd>{_inline(d)}</dd>" for t, d in b.items)
                                + "</dl>")
                elif isinstance(b, Table):
                    cap = f"<caption>{_inline(b.caption)}</caption>" if b.caption else ""
                    head = "".join(f"<th>{_inline(str(h))}</th>" for h in b.header)
                    rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in r) + "</tr>"
                                   for r in b.rows)
                    body.append(f"<div class=\"table\"><table>{cap}<thead><tr>{head}</tr></thead>"
                                f"<tbody>{rows}</tbody></table></div>")
                elif isinstance(b, Figure):
                    data = base64.b64encode((base / b.path).read_bytes()).decode("ascii")
                    cap = f"<figcaption>{_inline(b.caption)}</figcaption>" if b.caption else ""
                    body.append(f"<figure><img src=\"data:image/png;base64,{data}\" alt=\"{html.escape(b.alt)}\">"
                                f"{cap}</figure>")
            body.append("</section>")
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
                f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head>\n<body><main>\n"
                + "\n".join(body) + "\n</main></body></html>\n")

    def write(self, out_dir, stem: str = "report") -> tuple[Path, Path]:
        """Write ``stem.md`` and ``stem.html`` into ``out_dir``; return both paths."""
        out = Path(out_dir)
        md, page = out / f"{stem}.md", out / f"{stem}.html"
        md.write_text(self.to_markdown())
        page.write_text(self.to_html(out))
        return md, page


def _inline(text: str) -> str:
    """Escape ``text`` for HTML, then turn ```code``` and ``**bold**`` into elements."""
    t = html.escape(text, quote=False)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)


_CSS = """
body { margin: 0; font: 16px/1.5 system-ui, sans-serif; color: #1d2327; background: #fff; }
main { max-width: 1100px; margin: 0 auto; padding: 1.5rem 2rem 4rem; box-sizing: border-box; }
h1 { font-size: 1.8rem; margin-bottom: .3rem; } h2 { margin-top: 2.5rem; border-bottom: 1px solid #ccd; }
.lede { font-style: italic; color: #3c434a; } .intro { color: #3c434a; }
nav ul { columns: 2; padding-left: 1.2rem; list-style: none; }
code { font-size: .92em; background: #f1f3f5; padding: 0 .2em; border-radius: 3px; overflow-wrap: anywhere; }
p, dd, figcaption { overflow-wrap: anywhere; }
.table { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .92rem; }
caption { text-align: left; padding-bottom: .3rem; color: #3c434a; }
th, td { border: 1px solid #ccd; padding: .25rem .55rem; text-align: right; }
th:first-child, td:first-child { text-align: left; } thead th { background: #f1f3f5; }
figure { margin: 1rem 0; } img { max-width: 100%; height: auto; border: 1px solid #e4e6ea; }
figcaption { font-size: .9rem; color: #3c434a; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: .2rem 1rem; }
dt { font-weight: 600; } dd { margin: 0; }
"""
