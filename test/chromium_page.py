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
A page opened in headless Chromium over the DevTools protocol: its images, errors, screenshot.

Chromium runs with ``--remote-debugging-pipe`` (the protocol's JSON messages, each ended by a
NUL byte, on its file descriptors 3 and 4): no port, no WebSocket library. ``open_page`` loads
a file, waits for its ``load`` event, asks the page for every image's ``complete`` and natural
size, takes a screenshot of the viewport, and returns what the console said at level error
(``Runtime.consoleAPICalled``, ``Runtime.exceptionThrown`` and ``Log.entryAdded``, where a
failed image load or a Content-Security-Policy refusal shows up).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from html.parser import HTMLParser
import json
import os
from pathlib import Path
import select
import shutil
import signal
import subprocess
import tempfile
import time

CHROMIUM = shutil.which('chromium')
SKIP_REASON = ("no 'chromium' on PATH (Debian: apt-get install --no-install-recommends "
               'chromium; .ci/run installs it when run as root)')
FLAGS = ('--headless=new', '--no-sandbox', '--disable-gpu', '--remote-debugging-pipe',
         '--no-first-run', '--no-default-browser-check', '--disable-extensions',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         '--mute-audio', '--hide-scrollbars')
IMAGES = ('Array.from(document.images).map(i => ({src: i.src.slice(0, 40), '
          'complete: i.complete, width: i.naturalWidth, height: i.naturalHeight}))')


@dataclass
class PageCheck:
    """What Chromium saw of one page."""

    images: list[dict]
    errors: list[str] = field(default_factory=list)

    @property
    def broken_images(self) -> list[dict]:
        """Return the images that did not load or decode."""
        return [i for i in self.images if not (i['complete'] and i['width'] > 0)]


class DevTools:
    """The browser end of ``--remote-debugging-pipe``: send a command, wait for its answer."""

    def __init__(self, to_browser: int, from_browser: int, deadline: float):
        self.to_browser, self.from_browser, self.deadline = to_browser, from_browser, deadline
        self.buffer = b''
        self.events: list[dict] = []
        self.next_id = 0

    def _read_message(self) -> dict:
        while b'\0' not in self.buffer:
            left = self.deadline - time.monotonic()
            if left <= 0 or not select.select([self.from_browser], [], [], left)[0]:
                raise TimeoutError('Chromium did not answer in time')
            chunk = os.read(self.from_browser, 1 << 20)
            if not chunk:
                raise ConnectionError('Chromium closed its DevTools pipe')
            self.buffer += chunk
        message, self.buffer = self.buffer.split(b'\0', 1)
        return json.loads(message)

    def call(self, method: str, session: str | None = None, **params) -> dict:
        """Send ``method`` and return its result; events that arrive meanwhile are kept."""
        self.next_id += 1
        message = {'id': self.next_id, 'method': method, 'params': params}
        if session:
            message['sessionId'] = session
        os.write(self.to_browser, json.dumps(message).encode() + b'\0')
        while True:
            answer = self._read_message()
            if answer.get('id') == self.next_id:
                if 'error' in answer:
                    raise RuntimeError(f'{method}: {answer["error"]}')
                return answer['result']
            self.events.append(answer)

    def wait_for(self, method: str) -> dict:
        """Return the first event ``method`` (already received or still to come)."""
        seen = 0
        while True:
            for event in self.events[seen:]:
                if event.get('method') == method:
                    return event
            seen = len(self.events)
            self.events.append(self._read_message())


def _console_errors(events: list[dict]) -> list[str]:
    """Return the error-level console messages, exceptions and log entries among ``events``."""
    errors = []
    for event in events:
        method, params = event.get('method'), event.get('params', {})
        if method == 'Runtime.consoleAPICalled' and params['type'] in ('error', 'assert'):
            errors.append(' '.join(str(a.get('value', a.get('description', '')))
                                   for a in params['args']))
        elif method == 'Runtime.exceptionThrown':
            details = params['exceptionDetails']
            errors.append(f"{details.get('text', 'exception')} "
                          f"{details.get('exception', {}).get('description', '')}".strip())
        elif method == 'Log.entryAdded' and params['entry']['level'] == 'error':
            errors.append(f'{params["entry"]["source"]}: {params["entry"]["text"]}')
    return errors


def _inspect(devtools: DevTools, page: Path, screenshot: Path, width: int,
             height: int) -> PageCheck:
    target = devtools.call('Target.createTarget', url='about:blank')['targetId']
    session = devtools.call('Target.attachToTarget', targetId=target, flatten=True)['sessionId']
    for domain in ('Page', 'Runtime', 'Log'):
        devtools.call(f'{domain}.enable', session)
    devtools.call('Emulation.setDeviceMetricsOverride', session, width=width, height=height,
                  deviceScaleFactor=1, mobile=False)
    devtools.call('Page.navigate', session, url=page.resolve().as_uri())
    devtools.wait_for('Page.loadEventFired')
    images = devtools.call('Runtime.evaluate', session, expression=IMAGES,
                           returnByValue=True)['result']['value']
    shot = devtools.call('Page.captureScreenshot', session, format='png')['data']
    screenshot.write_bytes(base64.b64decode(shot))
    return PageCheck(images, _console_errors(devtools.events))


def _close(devtools: DevTools) -> None:
    """Ask Chromium to quit; it may close the pipe before it answers."""
    try:
        devtools.call('Browser.close')
    except ConnectionError:
        pass


def open_page(page: Path, screenshot: Path, width: int = 1200, height: int = 2000,
              timeout: float = 60.0) -> PageCheck:
    """Load ``page`` in headless Chromium; write a ``width`` x ``height`` PNG screenshot."""
    with tempfile.TemporaryDirectory(prefix='chromium_profile_') as profile:
        to_read, to_browser = os.pipe()  # Chromium reads commands on its fd 3
        from_browser, to_write = os.pipe()  # and writes answers on its fd 4
        stderr = open(Path(profile) / 'stderr.txt', 'wb')
        # bash puts the pipes on fds 3 and 4, then becomes Chromium (one process group)
        process = subprocess.Popen(
            ['bash', '-c', f'exec "$0" "$@" 3<&{to_read} 4>&{to_write}', CHROMIUM, *FLAGS,
             f'--user-data-dir={profile}/data', 'about:blank'],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
            pass_fds=(to_read, to_write), start_new_session=True)
        os.close(to_read)
        os.close(to_write)
        devtools = DevTools(to_browser, from_browser, time.monotonic() + timeout)
        try:
            check = _inspect(devtools, page, screenshot, width, height)
            _close(devtools)
            process.wait(timeout=20)
            return check
        except (TimeoutError, ConnectionError, RuntimeError) as error:
            stderr.flush()
            tail = (Path(profile) / 'stderr.txt').read_text(errors='replace')[-2000:]
            raise AssertionError(f'Chromium on {page.name}: {error}\n{tail}') from error
        finally:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            process.wait(timeout=20)
            os.close(to_browser)
            os.close(from_browser)
            stderr.close()


def png_size(data: bytes) -> tuple[int, int]:
    """Return ``(width, height)`` of PNG ``data`` (from its IHDR chunk); raise if not a PNG."""
    if not data.startswith(b'\x89PNG\r\n\x1a\n') or data[12:16] != b'IHDR':
        raise ValueError('not a PNG')
    return int.from_bytes(data[16:20], 'big'), int.from_bytes(data[20:24], 'big')


class _Tags(HTMLParser):
    """Every start tag of a page with its attributes."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def self_contained_figures(page: Path) -> list[bytes]:
    """
    Return the PNGs inlined in ``page``; fail on anything it would fetch.

    Allowed: ``<img src="data:image/png;base64,...">`` that decodes as a PNG, and plain
    ``<a href>`` links. Refused: any other ``src``, ``<link>``, ``<script>``, ``<iframe>``,
    ``<object>``, ``<embed>``, and ``url(`` in the page (a stylesheet's fetch).
    """
    text = page.read_text()
    parser = _Tags()
    parser.feed(text)
    assert 'url(' not in text.split('<body>')[0], page.name
    figures = []
    for tag, attributes in parser.tags:
        assert tag not in ('link', 'script', 'iframe', 'object', 'embed', 'base'), (page, tag)
        if tag == 'img':
            kind, _, encoded = attributes['src'].partition(',')
            assert kind == 'data:image/png;base64', (page, attributes['src'][:60])
            figures.append(base64.b64decode(encoded, validate=True))
            png_size(figures[-1])  # raises unless a PNG
        else:
            assert 'src' not in attributes and 'srcset' not in attributes, (page, tag)
            assert 'href' not in attributes or tag == 'a', (page, tag)
    return figures


def assert_renders(page: Path, screenshot: Path, figures: int) -> PageCheck:
    """Open ``page`` in Chromium: ``figures`` images, all loaded, no error, a screenshot."""
    check = open_page(page, screenshot)
    assert len(check.images) == figures, check.images
    assert check.broken_images == [], check.broken_images
    assert check.errors == [], check.errors
    shot = screenshot.read_bytes()
    assert len(shot) > 10_000 and png_size(shot) == (1200, 2000)
    return check
