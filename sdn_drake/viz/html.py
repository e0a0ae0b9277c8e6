"""``report.html`` beside a ``report.md``: the same text and tables, the figures and animations
inline, links to the Meshcat replays, one small stylesheet.

The page is one file; its figures, GIFs and replays stay beside it and are linked relatively, so
the folder opens from the file system (or moves as a whole) with no server and no network.
The markdown is converted with the ``markdown`` package (its ``tables`` extension), a small,
well-kept pure-Python dependency: tables are most of what the reports hold.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from urllib.parse import quote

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


def _asset(out_dir: Path, name: str, kind: str) -> str:
    """Checks that ``name`` is a relative path to an existing file under ``out_dir``; returns
    it URL-quoted for a relative link."""
    relative = PurePosixPath(str(name).replace("\\", "/"))
    if relative.is_absolute() or ".." in relative.parts:
        raise ValueError(f"{kind} {name!r} must be a path relative to {out_dir} inside it, "
                         "so that the report's links work when the folder moves")
    if not (out_dir / relative).is_file():
        raise FileNotFoundError(f"{kind} {name!r} not found in {out_dir}")
    return quote(str(relative))


def _figure_html(src: str, caption: str) -> str:
    return (f'<figure><img src="{src}" alt="{html.escape(caption, quote=True)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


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
        markdown_name: the markdown report to convert (its own ``![..](..)`` images and links
            stay as written, so they should be relative too).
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
            parts += [_figure_html(_asset(out_dir, name, heading[:-1].lower()), caption)
                      for name, caption in items]
    if replays:
        parts.append("<h2>Meshcat replays</h2>\n<p>Each opens in the browser from this folder "
                     "(no server needed); the animation plays and loops, and Meshcat's "
                     "Animations panel (Open Controls, top right) pauses and scrubs it.</p>")
        links = [f'<li><a href="{_asset(out_dir, name, "replay")}">{html.escape(caption)}</a>'
                 "</li>" for name, caption in replays]
        parts.append("<ul class=\"replays\">\n" + "\n".join(links) + "\n</ul>")
    page = markdown_to_html(text, title, "\n".join(parts))
    target = out_dir / html_name
    tmp = target.with_name(f".{target.name}.partial")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(target)
    return target
