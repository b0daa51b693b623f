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

"""``CountedLines``: a line per period to ``/rosout``, the rest counted, the count at the end."""

from diffdrive_pid.ros.node_support import CountedLines


def test_the_first_line_passes_the_rest_of_the_period_is_counted_and_flushed():
    lines = CountedLines(period=1e9)
    assert lines.take('episode 1 diverged') == 'episode 1 diverged'
    assert [lines.take(f'episode {n} diverged') for n in range(2, 6)] == [None] * 4
    assert lines.flush() == '4 more like it; the last: episode 5 diverged'
    assert lines.flush() is None  # flushed once


def test_a_line_after_the_period_says_how_many_were_held_back():
    lines = CountedLines(period=1e9)
    lines.take('a')
    lines.take('b')
    lines.last -= 2e9  # the period has passed
    line = lines.take('c')
    assert line.startswith('c (1 more like it in the last ') and line.endswith(' s)')
    assert lines.flush() is None


def test_a_zero_period_lets_every_line_through():
    lines = CountedLines(period=0.0)
    assert [lines.take(text) for text in 'abc'] == ['a', 'b', 'c']
    assert lines.flush() is None
