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
``python -m diffdrive_pid.cli.parameter_table [--check]``: the docs' scenario parameter table.

Rewrites the table between the markers in ``docs/node_graph.md`` from the scenario's schema
(``core.schema.parameter_table``, defaults of the ``default`` preset); with ``--check`` it
only tells whether the page is up to date (exit 1 if not). A tool of the source checkout (the
docs are not installed), not one of the package's executables.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.core.schema import parameter_table, table_in, with_table

DOCS_PAGE = Path(__file__).resolve().parents[2] / 'docs' / 'node_graph.md'


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or with ``--check`` compare) the table of ``--page``; returns the exit status."""
    parser = argparse.ArgumentParser(prog='python -m diffdrive_pid.cli.parameter_table',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='change nothing; exit 1 if the page differs from the schema')
    parser.add_argument('--page', type=Path, default=DOCS_PAGE,
                        help='the Markdown page that holds the table (default: %(default)s)')
    args = parser.parse_args(argv)
    text = args.page.read_text(encoding='utf-8')
    table = parameter_table(load_scenario())
    if args.check:
        if table_in(text) == table:
            return 0
        print(f'{args.page}: the scenario parameter table differs from the schema; run '
              'python -m diffdrive_pid.cli.parameter_table', file=sys.stderr)
        return 1
    updated = with_table(text, table)
    if updated != text:
        args.page.write_text(updated, encoding='utf-8')
        print(f'{args.page}: parameter table rewritten')
    return 0


if __name__ == '__main__':
    sys.exit(main())
