"""``report.html`` beside a ``report.md``: the same text and tables, the figures and animations
inline, links to the Meshcat replays, one small stylesheet.

The page is one file that holds its figures and GIFs (embedded as data URIs, each ``<img>``
naming its file in ``data-source``), so it shows whole when moved or sent alone; the Meshcat
replays are pages of their own beside it, linked relatively. Nothing needs a server or the
network.
The markdown is converted with the ``markdown`` package (its ``tables`` extension), a small,
well-kept pure-Python dependency: tables are most of what the reports hold.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from urllib.parse import quote, unquote

import markdown

STYLESHEET = """
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222;
       max-width: 1100px; margin: 2em auto; padding: 0 1.5em; }
h1, h2, h3 { line-height: 1.25; }
h2 { border-bottom: 1px solid #ddd; padding-bottom: 0.2em; margin-top: 1.8em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; }
th { background: #f3f3f3; }
tr:nth-child(even) td { background: #fafafa; }
code { background: #f3f3f3; padding: 0.05em 0.3em; border-radius: 3px; font-size: 90%; }
pre code { display: block; padding: 0.6em; overflow-x: auto; }
img { max-width: 100%; height: auto; }
figure { margin: 1.2em 0; }
figcaption { color: #555; font-size: 14px; }
ul.replays li { margin: 0.3em 0; }
"""


MIME_TYPES = {".png": "image/png", ".gif": "image/gif", ".svg": "image/svg+xml",
              ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}
"""The image files a report embeds, by suffix."""


def _asset(out_dir: Path, name: str, kind: str) -> PurePosixPath:
    """Checks that ``name`` is a relative path to an existing file under ``out_dir``; returns
    it as a relative path."""
    relative = PurePosixPath(str(name).replace("\\", "/"))
    if relative.is_absolute() or ".." in relative.parts:
        raise ValueError(f"{kind} {name!r} must be a path relative to {out_dir} inside it, "
                         "so that the report's links work when the folder moves")
    if not (out_dir / relative).is_file():
        raise FileNotFoundError(f"{kind} {name!r} not found in {out_dir}")
    return relative


def _data_uri(out_dir: Path, relative: PurePosixPath) -> str:
    """The image file as a ``data:`` URI; ValueError for a file that is not an image."""
    mime = MIME_TYPES.get(relative.suffix.lower())
    if mime is None:
        raise ValueError(f"{relative}: not an image the report can embed "
                         f"({', '.join(MIME_TYPES)})")
    return f"data:{mime};base64," + base64.b64encode((out_dir / relative).read_bytes()).decode()


def _figure_html(out_dir: Path, relative: PurePosixPath, caption: str) -> str:
    return (f'<figure><img src="{_data_uri(out_dir, relative)}" '
            f'data-source="{html.escape(str(relative), quote=True)}" '
            f'alt="{html.escape(caption, quote=True)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _embed_markdown_images(page: str, out_dir: Path) -> str:
    """The markdown's own images (``![..](file.png)``) embedded where the file is an image
    inside ``out_dir``; other sources are left as written."""
    def embed(match):
        source = html.unescape(match[2])
        relative = PurePosixPath(unquote(source))
        if relative.is_absolute() or ".." in relative.parts or ":" in source \
                or relative.suffix.lower() not in MIME_TYPES \
                or not (out_dir / relative).is_file():
            return match[0]
        return (f'<img{match[1]} src="{_data_uri(out_dir, relative)}" '
                f'data-source="{html.escape(str(relative), quote=True)}"')
    return re.sub(r'<img([^>]*?) src="([^"]*)"', embed, page)


def markdown_to_html(markdown_text: str, title: str, extra_body: str = "") -> str:
    """A complete HTML page (inline stylesheet) from markdown; ``extra_body`` (HTML) is
    appended after the converted text. HTML written in the markdown is shown as text, never
    passed into the page (a report quotes file names and values it was given)."""
    converter = markdown.Markdown(extensions=["tables", "fenced_code", "sane_lists"],
                                  output_format="html")
    converter.preprocessors.deregister("html_block")
    converter.inlinePatterns.deregister("html")
    body = converter.convert(markdown_text)
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{STYLESHEET}</style>\n</head>\n"
            f"<body>\n{body}\n{extra_body}\n</body>\n</html>\n")


def write_html_report(out_dir, markdown_name: str = "report.md", html_name: str = "report.html",
                      figures: Sequence[tuple[str, str]] = (),
                      animations: Sequence[tuple[str, str]] = (),
                      replays: Sequence[tuple[str, str]] = (), title: str | None = None) -> Path:
    """Writes ``out_dir/html_name`` from ``out_dir/markdown_name``.

    Args:
        out_dir: the run's folder; every file named below is relative to it.
        markdown_name: the markdown report to convert (its own ``![..](..)`` images inside
            ``out_dir`` are embedded too; its links stay as written, so they should be
            relative).
        html_name: the page to write (atomically).
        figures: (file, caption) pairs of images (PNG, SVG) shown under "Figures".
        animations: (file, caption) pairs of GIFs shown under "Animations" (they play inline).
        replays: (file, caption) pairs of Meshcat replay pages linked under "Meshcat replays".
        title: the page title; by default the markdown's first ``# `` heading.

    Raises FileNotFoundError for a missing markdown report or asset, ValueError for an asset
    path that is absolute or leaves ``out_dir``. Returns the path written.
    """
    out_dir = Path(out_dir)
    source = out_dir / markdown_name
    if not source.is_file():
        raise FileNotFoundError(f"markdown report {source} not found")
    text = source.read_text(encoding="utf-8")
    if title is None:
        heading = next((line[2:].strip() for line in text.splitlines()
                        if line.startswith("# ")), "")
        title = heading or source.stem
    parts = []
    for heading, items in (("Figures", figures), ("Animations", animations)):
        if items:
            parts.append(f"<h2>{heading}</h2>")
            parts += [_figure_html(out_dir, _asset(out_dir, name, heading[:-1].lower()),
                                   caption) for name, caption in items]
    if replays:
        parts.append("<h2>Meshcat replays</h2>\n<p>Each opens in the browser from this folder "
                     "(no server needed); the animation plays and loops, and Meshcat's "
                     "Animations panel (Open Controls, top right) pauses and scrubs it.</p>")
        links = [f'<li><a href="{quote(str(_asset(out_dir, name, "replay")))}">'
                 f"{html.escape(caption)}</a></li>" for name, caption in replays]
        parts.append("<ul class=\"replays\">\n" + "\n".join(links) + "\n</ul>")
    page = _embed_markdown_images(markdown_to_html(text, title, "\n".join(parts)), out_dir)
    target = out_dir / html_name
    tmp = target.with_name(f".{target.name}.partial")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(target)
    return target
