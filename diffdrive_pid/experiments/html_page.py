# Copyright 2026 The diffdrive_pid Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
A report's Markdown as one self-contained HTML page beside it (``report.md`` -> ``report.html``).

The Markdown is rendered by markdown-it-py (CommonMark with tables; raw HTML in the text is
shown as text, never passed through). Every image is read from the report's folder and
inlined as a base64 ``data:`` URI, the stylesheet is inline, and a Content-Security-Policy
forbids anything else: the page opens offline, alone, in any browser. ``report_files``
returns the Markdown and its page together, for one atomic write of both.
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path
from typing import Iterator, Mapping, Sequence
from urllib.parse import unquote, urlsplit

from markdown_it import MarkdownIt
from markdown_it.token import Token

IMAGE_TYPES = {'.png': 'image/png'}  # what the report writers draw (experiments.plots)
POLICY = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
STYLE = """
body { font-family: system-ui, sans-serif; line-height: 1.45; color: #1b1b1b;
       max-width: 72rem; margin: 2rem auto; padding: 0 1.5rem; }
h1, h2, h3 { line-height: 1.2; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2rem; margin-top: 2.2rem; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.92rem; display: block;
        overflow-x: auto; }
th, td { border: 1px solid #bbb; padding: 0.25rem 0.55rem; }
th { background: #eee; }
tr:nth-child(even) td { background: #f7f7f7; }
code { background: #f0f0f0; padding: 0 0.2rem; border-radius: 3px; font-size: 0.9em; }
pre { background: #f0f0f0; padding: 0.6rem; overflow-x: auto; }
pre code { padding: 0; }
img { max-width: 100%; height: auto; display: block; margin: 1rem 0; }
"""


def _parser() -> MarkdownIt:
    return MarkdownIt('commonmark', {'html': False}).enable('table')


def _images(tokens: Sequence[Token]) -> Iterator[Token]:
    """Yield every image token, at any depth (images live in inline tokens' children)."""
    for token in tokens:
        if token.type == 'image':
            yield token
        if token.children:
            yield from _images(token.children)


def data_uri(folder: Path, source: str, figures: Mapping[str, bytes] | None = None) -> str:
    """
    Return the image at ``source`` (a path relative to ``folder``) as a ``data:`` URI.

    ``figures`` (name -> PNG bytes) are figures not yet on disk, written with the page.
    """
    parts = urlsplit(source)
    relative = Path(unquote(parts.path))
    if parts.scheme or parts.netloc or relative.is_absolute() or '..' in relative.parts:
        raise ValueError(f'a self-contained page inlines only figures in its folder, not '
                         f'{source!r}')
    kind = IMAGE_TYPES.get(relative.suffix.lower())
    if kind is None:
        raise ValueError(f'cannot inline {source!r}: not one of {sorted(IMAGE_TYPES)}')
    figures = figures or {}
    name = relative.as_posix()
    data = figures[name] if name in figures else (folder / relative).read_bytes()
    encoded = base64.b64encode(data).decode('ascii')
    return f'data:{kind};base64,{encoded}'


def _title(tokens: Sequence[Token], default: str) -> str:
    """Return the text of the first level-1 heading, or ``default``."""
    for opening, inline in zip(tokens, tokens[1:]):
        if opening.type == 'heading_open' and opening.tag == 'h1':
            return inline.content
    return default


def markdown_page(text: str, folder: str | os.PathLike, title: str = 'report',
                  figures: Mapping[str, bytes] | None = None) -> str:
    """
    Return ``text`` (Markdown) as a self-contained HTML page.

    Images are read from ``folder`` (where the Markdown lives) or taken from ``figures``; a
    missing figure raises ``FileNotFoundError`` and an external or non-PNG one ``ValueError``:
    the page never points outside itself.
    """
    parser = _parser()
    tokens = parser.parse(text)
    for image in _images(tokens):
        image.attrSet('src', data_uri(Path(folder), str(image.attrGet('src')), figures))
    body = parser.renderer.render(tokens, parser.options, {})
    return ('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta http-equiv="Content-Security-Policy" content="{POLICY}">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<title>{html.escape(_title(tokens, title))}</title>\n'
            f'<style>{STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n')


def html_path(markdown_path: str | os.PathLike) -> Path:
    """Return where the page of ``markdown_path`` goes: beside it, ``.html`` for ``.md``."""
    return Path(markdown_path).with_suffix('.html')


def report_files(markdown_path: str | os.PathLike, text: str,
                 figures: Mapping[str, bytes] | None = None) -> dict[Path, str]:
    """Return ``{report.md: text, report.html: its page}``, to be written together."""
    path = Path(markdown_path)
    return {path: text, html_path(path): markdown_page(text, path.parent, path.stem, figures)}


__all__ = ['data_uri', 'html_path', 'markdown_page', 'report_files']
