"""A small document model for the demo's report: built once as data, written as markdown and as HTML.

A :class:`Document` is a title, some opening blocks and :class:`Section` s of blocks. Blocks:
:class:`Paragraph`, :class:`Lines` (a paragraph with line breaks), :class:`Bullets`,
:class:`Table` (cell texts), :class:`CodeBlock` and :class:`Figures` (pictures side by side).
Text inside a paragraph, a line or a bullet is a sequence of spans: plain ``str``, :class:`Bold`,
:class:`Code` and :class:`Link`.

- :func:`to_markdown`: the markdown text (pictures linked by their paths).
- :func:`to_html`: one self-contained page from the ``report.html`` template beside this module
  (``string.Template``: ``$title``, ``$body``), pictures embedded as ``data:`` URIs.
"""

from __future__ import annotations

import base64
import html
import re
import string
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

TEMPLATE = Path(__file__).resolve().parent / "report.html"
"""The HTML page around the body (package data)."""


@dataclass(frozen=True)
class Bold:
    """Bold text."""

    text: str


@dataclass(frozen=True)
class Code:
    """Inline code."""

    text: str


@dataclass(frozen=True)
class Link:
    """A link."""

    text: str
    href: str
    """The target, relative to the document's folder or absolute."""


Span = str | Bold | Code | Link
"""A piece of running text; a ``str`` is plain text."""


@dataclass
class Paragraph:
    """One paragraph."""

    spans: Sequence[Span]


@dataclass
class Lines:
    """A paragraph of several lines (hard line breaks between them)."""

    lines: Sequence[Sequence[Span]]


@dataclass
class Bullets:
    """A bullet list."""

    items: Sequence[Sequence[Span]]


@dataclass
class Table:
    """A table of cell texts (numbers already formatted)."""

    head: list[str]
    rows: list[list[str]]


@dataclass
class CodeBlock:
    """A block of preformatted text (e.g. a command line)."""

    text: str


@dataclass(frozen=True)
class Picture:
    """An image file and its caption."""

    path: str
    """PNG file, relative to the document's folder."""
    caption: str


@dataclass
class Figures:
    """Pictures side by side."""

    pictures: Sequence[Picture]


Block = Paragraph | Lines | Bullets | Table | CodeBlock | Figures


@dataclass
class Section:
    """A titled section."""

    title: str
    blocks: list[Block] = field(default_factory=list)


@dataclass
class Document:
    """A title, the blocks under it and the sections."""

    title: str
    intro: list[Block] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)


def _write_spans(spans: Sequence[Span], bold: Callable[[str], str], code: Callable[[str], str],
                 link: Callable[[str, str], str], plain: Callable[[str], str]) -> str:
    """The spans, each written by the function of its kind (``link(text, href)``), joined."""
    out = []
    for s in spans:
        if isinstance(s, Bold):
            out.append(bold(s.text))
        elif isinstance(s, Code):
            out.append(code(s.text))
        elif isinstance(s, Link):
            out.append(link(s.text, s.href))
        else:
            out.append(plain(s))
    return "".join(out)


# ---- markdown ----------------------------------------------------------------------------------

def _md_spans(spans: Sequence[Span]) -> str:
    return _write_spans(spans, lambda t: f"**{t}**", lambda t: f"`{t}`", lambda t, href: f"[{t}]({href})",
                        lambda t: t)


def _md_block(b: Block) -> str:
    if isinstance(b, Paragraph):
        return _md_spans(b.spans)
    if isinstance(b, Lines):
        return "  \n".join(_md_spans(line) for line in b.lines)  # two trailing spaces: a line break
    if isinstance(b, Bullets):
        return "\n".join("- " + _md_spans(item) for item in b.items)
    if isinstance(b, Table):
        lines = ["| " + " | ".join(b.head) + " |", "|" + "|".join("---" for _ in b.head) + "|"]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in b.rows])
    if isinstance(b, CodeBlock):
        return f"```\n{b.text}\n```"
    if isinstance(b, Figures):
        return " ".join(f"![{p.caption}]({p.path})" for p in b.pictures)
    raise TypeError(f"not a block: {b!r}")


def to_markdown(doc: Document) -> str:
    """The document as markdown: blocks separated by blank lines, ``#`` title, ``##`` sections."""
    parts = [f"# {doc.title}", *map(_md_block, doc.intro)]
    for s in doc.sections:
        parts += [f"## {s.title}", *map(_md_block, s.blocks)]
    return "\n\n".join(parts) + "\n"


# ---- HTML --------------------------------------------------------------------------------------

_NUMERIC = re.compile(r"^[-+]?\d[\d.]*( ± [\d.]+)?%?$")
"""Table cells that read as a number (right-aligned)."""


def _html_spans(spans: Sequence[Span]) -> str:
    return _write_spans(spans, lambda t: f"<b>{html.escape(t)}</b>", lambda t: f"<code>{html.escape(t)}</code>",
                        lambda t, href: f'<a href="{html.escape(href)}">{html.escape(t)}</a>', html.escape)


def _data_uri(path: Path, fallback: str) -> str:
    """A PNG as a ``data:`` URI (the relative link when the file is missing)."""
    if not path.is_file():
        return html.escape(fallback)
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _cell(text: str, tag: str) -> str:
    return (f'<{tag} class="num">' if _NUMERIC.match(text) else f"<{tag}>") + html.escape(text) + f"</{tag}>"


def _html_block(b: Block, base: Path) -> str:
    if isinstance(b, Paragraph):
        return f"<p>{_html_spans(b.spans)}</p>"
    if isinstance(b, Lines):
        return "<p>" + "<br>\n".join(_html_spans(line) for line in b.lines) + "</p>"
    if isinstance(b, Bullets):
        return "<ul>" + "".join(f"<li>{_html_spans(item)}</li>" for item in b.items) + "</ul>"
    if isinstance(b, Table):
        return ("<table><thead><tr>" + "".join(_cell(c, "th") for c in b.head) + "</tr></thead><tbody>"
                + "".join("<tr>" + "".join(_cell(c, "td") for c in r) + "</tr>" for r in b.rows)
                + "</tbody></table>")
    if isinstance(b, CodeBlock):
        return f"<pre><code>{html.escape(b.text)}</code></pre>"
    if isinstance(b, Figures):
        return '<div class="pics">' + " ".join(
            f'<figure><img src="{_data_uri(base / p.path, p.path)}" alt="{html.escape(p.caption)}">'
            f"<figcaption>{html.escape(p.caption)}</figcaption></figure>" for p in b.pictures) + "</div>"
    raise TypeError(f"not a block: {b!r}")


def to_html(doc: Document, base: Path) -> str:
    """The document as one self-contained HTML page (:data:`TEMPLATE`); pictures under ``base``
    are embedded."""
    body = [f"<h1>{html.escape(doc.title)}</h1>", *(_html_block(b, base) for b in doc.intro)]
    for s in doc.sections:
        body += [f"<h2>{html.escape(s.title)}</h2>", *(_html_block(b, base) for b in s.blocks)]
    page = string.Template(TEMPLATE.read_text(encoding="utf-8"))
    return page.substitute(title=html.escape(doc.title), body="\n".join(body))
