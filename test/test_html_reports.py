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
Every report also as one self-contained HTML page, checked in headless Chromium.

The study and ``certify`` run here with their smallest settings; the pages of ``reproduce``,
``validate`` and ``identify`` are checked beside their own runs (test_reproduce, test_validate,
test_identify_cli).
"""

import base64
import os
from pathlib import Path
import re
import subprocess
import sys

from chromium_page import (assert_renders, CHROMIUM, open_page, self_contained_figures,
                           SKIP_REASON)
from diffdrive_pid.experiments.html_page import markdown_page, report_files
from diffdrive_pid.experiments.plots import error_figure
import numpy as np
import pytest
import yaml

SMALL_SET = Path(__file__).resolve().parent / 'data' / 'small_robust_set.yaml'
ROBUST = {'velocity': {'kp': 7.6233, 'ki': 4.664, 'kd': 0.9659},  # as in test_certify
          'azimuth': {'kp': 1.7419, 'ki': 7.9316, 'kd': 0.18171}, 'lateral_gain': 0.24693}
# each report: the command (OUT: its folder) and the Markdown it writes
REPORTS = {
    'study': (['reproduce', '--algorithms', 'ga,random', '--seeds', '2', '--evaluations', '30',
               '--workers', '1', '--output', 'OUT'], 'report.md'),
    'certify': (['certify', 'OUT/gains.yaml', '--scenarios', str(SMALL_SET), '-o', 'OUT'],
                'certificate.md'),
}
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason=SKIP_REASON)


def run(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def figure(path):
    t = np.linspace(0.0, 1.0, 50)
    return error_figure(path, {'e': (t, np.sin(6 * t))}, 'e [m]', 'a figure')


@pytest.fixture(scope='module', params=sorted(REPORTS))
def report(request, tmp_path_factory):
    """Run one report's command for real; return its Markdown's path."""
    folder = tmp_path_factory.mktemp(request.param)
    if request.param == 'certify':
        (folder / 'gains.yaml').write_text(yaml.safe_dump({'/**': {'ros__parameters': ROBUST}}))
    command, name = REPORTS[request.param]
    result = run(*[word.replace('OUT', str(folder)) for word in command])
    assert result.returncode == 0, result.stderr
    return folder / name


def test_a_page_inlines_its_figures_renders_tables_and_shows_raw_html_as_text(tmp_path):
    png = figure(tmp_path / 'fig one.png').read_bytes()
    text = ('# A title\n\n| a | b |\n|---|---:|\n| 1 | 2 |\n\n![one](fig%20one.png)\n\n'
            '<script>alert(1)</script> and `x < y`\n')
    files = report_files(tmp_path / 'report.md', text)
    assert list(files) == [tmp_path / 'report.md', tmp_path / 'report.html']
    page = files[tmp_path / 'report.html']
    assert files[tmp_path / 'report.md'] == text
    assert '<title>A title</title>' in page
    assert '<th>a</th>' in page and '<td style="text-align:right">2</td>' in page
    assert f'src="data:image/png;base64,{base64.b64encode(png).decode()}"' in page
    assert '<script>' not in page and '&lt;script&gt;alert(1)&lt;/script&gt;' in page
    (tmp_path / 'report.html').write_text(page)
    assert self_contained_figures(tmp_path / 'report.html') == [png]


def test_figures_not_yet_on_disk_are_taken_from_memory(tmp_path):
    png = figure(tmp_path / 'elsewhere.png').read_bytes()
    page = markdown_page('![fit](fit.png)\n', tmp_path / 'empty', figures={'fit.png': png})
    assert base64.b64encode(png).decode() in page


@pytest.mark.parametrize('source, error', [
    ('missing.png', FileNotFoundError), ('http://example.invalid/a.png', ValueError),
    ('/etc/a.png', ValueError), ('../a.png', ValueError), ('a.svg', ValueError)])
def test_a_figure_the_page_cannot_hold_is_refused(tmp_path, source, error):
    with pytest.raises(error):
        markdown_page(f'![x]({source})\n', tmp_path)


@needs_chromium
def test_the_browser_check_sees_a_broken_image_and_a_console_error(tmp_path):
    page = tmp_path / 'broken.html'
    good = base64.b64encode(figure(tmp_path / 'good.png').read_bytes()).decode()
    page.write_text('<!DOCTYPE html><html><head><meta charset="utf-8"></head><body>'
                    f'<img src="data:image/png;base64,{good}"><img src="missing.png">'
                    "<script>console.error('boom'); no_such_function();</script></body></html>")
    check = open_page(page, tmp_path / 'shot.png')
    assert [i['complete'] and i['width'] > 0 for i in check.images] == [True, False]
    assert len(check.broken_images) == 1
    assert 'boom' in check.errors
    assert any('ERR_FILE_NOT_FOUND' in e for e in check.errors), check.errors
    assert any('no_such_function' in e for e in check.errors), check.errors
    with pytest.raises(AssertionError):
        assert_renders(page, tmp_path / 'shot.png', 2)


def test_each_report_has_its_self_contained_page_beside_it(report):
    page = report.with_suffix('.html')
    markdown = report.read_text()
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', markdown)
    assert self_contained_figures(page) == [(report.parent / link).read_bytes()
                                            for link in links]
    assert page.read_text() == report_files(report, markdown)[page]  # from this Markdown
    assert not [p.name for p in report.parent.iterdir() if p.name.startswith('.')]  # no temps


@needs_chromium
def test_each_report_renders_in_chromium(report):
    figures = len(re.findall(r'!\[[^\]]*\]\(', report.read_text()))
    check = assert_renders(report.with_suffix('.html'), report.parent / 'screenshot.png',
                           figures)
    assert all(i['src'].startswith('data:image/png;base64,') for i in check.images)
