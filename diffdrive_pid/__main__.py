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

"""``python -m diffdrive_pid <executable> [args]``: the same as ``ros2 run diffdrive_pid``."""

import sys

from diffdrive_pid.executables import EXECUTABLES, run


def main(argv: list[str] | None = None) -> int:
    """Dispatch to the named executable's ``main``."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ('-h', '--help'):
        print('usage: python -m diffdrive_pid <executable> [args]\n\nexecutables: '
              + ', '.join(sorted(EXECUTABLES)))
        return 0 if argv else 2
    name = argv[0]
    if name not in EXECUTABLES:
        known = ', '.join(sorted(EXECUTABLES))
        print(f'diffdrive_pid: unknown executable {name!r} (known: {known})', file=sys.stderr)
        return 2
    sys.argv = [f'diffdrive_pid {name}'] + argv[1:]
    return run(name)


if __name__ == '__main__':
    sys.exit(main())
