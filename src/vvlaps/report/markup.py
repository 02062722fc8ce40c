"""A report as a list of sections, rendered to markdown and to a standalone HTML page from the same structure
(so the two can never disagree)."""

from __future__ import annotations

import html
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Link:
    text: str
    href: str


Cell = str | Link


@dataclass
class Table:
    headers: list[str]
    rows: list[list[Cell]]
    align: str = ""  # one of l/r per column; default: the first column left, the rest right
    caption: str = ""
    total_rows: tuple[int, ...] = ()  # row indices drawn as totals (bold)

    def aligns(self) -> str:
        return self.align or "l" + "r" * (len(self.headers) - 1)


@dataclass(frozen=True)
class Image:
    path: str  # relative to the report folder
    alt: str


@dataclass
class Section:
    title: str
    blocks: list[str | Table | Image] = field(default_factory=list)
    anchor: str = ""

    def add(self, *blocks: str | Table | Image) -> Section:
        self.blocks.extend(blocks)
        return self


def _md_cell(c: Cell) -> str:
    text = f"[{c.text}]({c.href})" if isinstance(c, Link) else c
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(title: str, intro: list[str], sections: list[Section]) -> str:
    out = [f"# {title}", ""]
    for p in intro:
        out += [p, ""]
    out += ["Contents: " + " · ".join(f"[{s.title}](#{s.anchor})" for s in sections), ""]
    for s in sections:
        out += [f'<a id="{s.anchor}"></a>', "", f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, Table):
                if b.caption:
                    out += [f"*{b.caption}*", ""]
                out.append("| " + " | ".join(b.headers) + " |")
                out.append("|" + "|".join("---:" if a == "r" else "---" for a in b.aligns()) + "|")
                for i, row in enumerate(b.rows):
                    cells = [_md_cell(c) for c in row]
                    if i in b.total_rows:
                        cells = [f"**{c}**" if c else c for c in cells]
                    out.append("| " + " | ".join(cells) + " |")
            elif isinstance(b, Image):
                out.append(f"![{b.alt}]({b.path})")
            else:
                out.append(b)
            out.append("")
    return "\n".join(out)


CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1150px;
       color: #1d2329; line-height: 1.45; padding: 0 1em; }
h1 { border-bottom: 2px solid #2d6cdf; padding-bottom: .3em; }
h2 { margin-top: 2em; border-bottom: 1px solid #d0d7de; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13.5px; }
th, td { border: 1px solid #d0d7de; padding: 4px 9px; }
th { background: #f0f3f6; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.l, th.l { text-align: left; }
tr.total td { font-weight: 600; background: #f6f8fa; }
tr:hover td { background: #fafbfc; }
caption { caption-side: top; text-align: left; font-style: italic; color: #57606a; padding-bottom: .3em; }
img { max-width: 100%; border: 1px solid #eaeef2; margin: .4em 0; }
nav a { margin-right: 1em; }
p.note { color: #57606a; font-size: 13px; }
code { background: #f0f3f6; padding: 0 3px; border-radius: 3px; }
"""


def _inline(text: str) -> str:
    """Escape, then turn `code` spans into <code> (the only markup the paragraphs use)."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _html_cell(c: Cell) -> str:
    if isinstance(c, Link):
        return f'<a href="{html.escape(c.href, quote=True)}">{html.escape(c.text)}</a>'
    return html.escape(c)


def to_html(title: str, intro: list[str], sections: list[Section]) -> str:
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    out += [f"<p>{_inline(p)}</p>" for p in intro]
    out.append("<nav>" + "".join(f'<a href="#{s.anchor}">{html.escape(s.title)}</a>' for s in sections) + "</nav>")
    for s in sections:
        out.append(f'<h2 id="{s.anchor}">{html.escape(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, Table):
                al = b.aligns()
                out.append("<table>")
                if b.caption:
                    out.append(f"<caption>{html.escape(b.caption)}</caption>")
                out.append(
                    "<tr>"
                    + "".join(f'<th class="{a}">{html.escape(h)}</th>' for h, a in zip(b.headers, al, strict=True))
                    + "</tr>"
                )
                for i, row in enumerate(b.rows):
                    cls = ' class="total"' if i in b.total_rows else ""
                    tds = "".join(f'<td class="{a}">{_html_cell(c)}</td>' for c, a in zip(row, al, strict=True))
                    out.append(f"<tr{cls}>{tds}</tr>")
                out.append("</table>")
            elif isinstance(b, Image):
                out.append(f'<img src="{html.escape(b.path, quote=True)}" alt="{html.escape(b.alt, quote=True)}">')
            else:
                cls = ' class="note"' if b.startswith(("Note", "Cells:", "Intervals")) else ""
                out.append(f"<p{cls}>{_inline(b)}</p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
