"""report.html: the run's report.md as one self-contained page.

:func:`page` turns the markdown of the report (the small subset the stages write: headings,
pipe tables, bullet lists, paragraphs, fenced code, ``**bold**``, ```code```, links and images)
into HTML. Every image a paragraph shows (``![caption](plots/x.png)``) is embedded as a base64
``data:`` URI; a paragraph that is only a link to a local ``.mp4`` becomes a ``<video>`` with a
``data:video/mp4`` source (a ``.gif``, an ``<img>``). Nothing is fetched: no script, no external
style sheet, font or image; links stay plain links. A file that is missing is named in the page
instead of being referenced.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from pathlib import Path

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".gif": "image/gif", ".svg": "image/svg+xml",
         ".mp4": "video/mp4", ".webm": "video/webm"}
_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")
_MEDIA_LINK = re.compile(r"^\[([^\]]+)\]\(([^)\s]+\.(?:mp4|webm|gif))\)$")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_CODE = re.compile(r"`([^`]+)`")

STYLE = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #222; margin: 0; background: #fafafa; }
main { max-width: 1180px; margin: 0 auto; padding: 18px 28px 60px; background: #fff; }
h1 { font-size: 1.6em; margin: 0.2em 0 0.3em; }
h2 { font-size: 1.3em; border-bottom: 1px solid #ddd; padding-bottom: 3px; margin-top: 1.6em; }
h3 { font-size: 1.08em; margin: 1.2em 0 0.4em; }
p.lead { font-size: 1.05em; margin-top: 0; }
table { border-collapse: collapse; margin: 0.4em 0 0.8em; font-size: 0.92em; }
th, td { border: 1px solid #d4d4d4; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f1f1f1; }
tr:nth-child(even) td { background: #fbfbfb; }
code { font: 0.9em ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; background: #f3f3f3; padding: 0 3px; }
pre { background: #f6f6f6; border: 1px solid #e2e2e2; padding: 8px 10px; overflow-x: auto; font-size: 0.85em; }
pre code { background: none; padding: 0; }
.figures { display: flex; flex-wrap: wrap; gap: 14px; align-items: flex-start; margin: 0.5em 0 1em; }
figure { margin: 0; flex: 1 1 430px; max-width: 100%; }
figure img, figure video { max-width: 100%; height: auto; border: 1px solid #e4e4e4; }
figcaption { font-size: 0.85em; color: #555; margin-top: 2px; }
.missing { color: #a33; font-style: italic; }
.banner { background: #fff3cd; border: 1px solid #e0c36a; padding: 8px 12px; }
#summary { border-bottom: 3px solid #ccc; padding-bottom: 10px; }
"""


def data_uri(path: Path) -> str:
    """``data:<mime>;base64,…`` of a file."""
    mime = _MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _inline(text: str) -> str:
    """Escaped text with ``code`` spans, links and **bold** (which may hold code spans)."""
    codes: list[str] = []

    def stash(m: re.Match) -> str:
        codes.append(f"<code>{html.escape(m.group(1))}</code>")
        return f"\x00{len(codes) - 1}\x00"

    t = html.escape(_CODE.sub(stash, text.replace("\x00", "")))
    t = _LINK.sub(lambda m: f'<a href="{m.group(2)}">{m.group(1)}</a>', t)
    t = _BOLD.sub(r"<strong>\1</strong>", t)
    return re.sub("\x00(\\d+)\x00", lambda m: codes[int(m.group(1))], t)


def _cells(line: str) -> list[str]:
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|"):
        s = s[:-1]
    return [c.strip() for c in s.split("|")]


def _figure(caption: str, src: str, base: Path) -> str:
    path = (base / src) if not Path(src).is_absolute() else Path(src)
    cap = f"<figcaption>{_inline(caption)}</figcaption>" if caption else ""
    if src.startswith(("http://", "https://", "//")) or not path.is_file():
        return f'<p class="missing">missing file: {html.escape(src)}</p>'
    uri = data_uri(path)
    alt = html.escape(caption)
    if path.suffix.lower() in (".mp4", ".webm"):
        mime = _MIME[path.suffix.lower()]
        return (f'<figure><video controls autoplay muted loop playsinline preload="auto" title="{alt}">'
                f'<source src="{uri}" type="{mime}">your browser cannot play this {mime} video</video>{cap}</figure>')
    return f'<figure><img src="{uri}" alt="{alt}">{cap}</figure>'


class _Slugs:
    def __init__(self) -> None:
        self.seen: dict[str, int] = {}

    def __call__(self, text: str) -> str:
        slug = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
        n = self.seen.get(slug, 0)
        self.seen[slug] = n + 1
        return slug if n == 0 else f"{slug}-{n + 1}"


def markdown_to_html(md: str, base: Path, slugs: _Slugs | None = None) -> str:
    """HTML of the markdown subset the report uses; media paths relative to ``base``."""
    slugs = slugs or _Slugs()
    lines = md.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        s = line.strip()
        if not s:
            i += 1
            continue
        if s.startswith("```"):
            lang = s[3:].strip()
            body = []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith("```"):
                body.append(lines[i])
                i += 1
            i += 1
            cls = f' class="language-{html.escape(lang)}"' if lang else ""
            out.append(f"<pre><code{cls}>{html.escape(chr(10).join(body))}</code></pre>")
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", s)
        if m:
            level = len(m.group(1))
            out.append(f'<h{level} id="{slugs(m.group(2))}">{_inline(m.group(2))}</h{level}>')
            i += 1
            continue
        if s.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            head, body = rows[0], rows[1:]
            if body and all(re.fullmatch(r":?-{1,}:?", c) for c in body[0] if c):
                body = body[1:]
            t = ["<table>", "<thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr></thead>", "<tbody>"]
            t += ["<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body]
            t.append("</tbody></table>")
            out.append("\n".join(t))
            continue
        if s.startswith(("- ", "* ")):
            items = []
            while i < len(lines) and lines[i].strip().startswith(("- ", "* ")):
                items.append(lines[i].strip()[2:])
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in items) + "</ul>")
            continue
        para = []
        while i < len(lines) and lines[i].strip() and not lines[i].strip().startswith(("#", "|", "```", "- ", "* ")):
            para.append(lines[i].strip())
            i += 1
        if not para:  # a line that only looks like a block start ("#hashtag"): plain text
            para, i = [s], i + 1
        media = [(_IMAGE.match(p) or _MEDIA_LINK.match(p)) for p in para]
        if all(media):
            out.append('<div class="figures">' + "".join(_figure(mm.group(1), mm.group(2), base) for mm in media) + "</div>")
        elif len(para) == 1 and para[0].startswith("**") and "not reproducible" in para[0]:
            out.append(f'<p class="banner">{_inline(para[0])}</p>')
        else:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


def page(title: str, sections: Sequence[tuple[str, str]], base: Path) -> str:
    """The whole page: ``sections`` are (element id, markdown), each one ``<section>``
    (the id ``header`` makes a ``<header>``)."""
    slugs = _Slugs()
    body = []
    for sid, md in sections:
        tag = "header" if sid == "header" else "section"
        body.append(f'<{tag} id="{html.escape(sid)}">\n{markdown_to_html(md, base, slugs)}\n</{tag}>')
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<main>\n"
        + "\n".join(body)
        + "\n</main>\n</body>\n</html>\n"
    )


__all__ = ["data_uri", "markdown_to_html", "page"]
