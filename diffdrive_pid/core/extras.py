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

"""The optional parts (``setup.py`` extras): MuJoCo, Ray, the live view; imported when used."""

import importlib
from types import ModuleType

from diffdrive_pid.core.errors import UsageError

EXTRAS = {'mujoco': 'MuJoCo (--plant mujoco, mujoco_simulator, validate)',
          'ray': 'Ray (--cluster ray)',
          'live': 'The live view (--live)'}
# an extra's distribution (setup.py, requirements.txt) and module, where not its name
DISTRIBUTIONS = {'live': 'foxglove-sdk'}
MODULES = {'live': 'foxglove'}


def import_extra(name: str) -> ModuleType:
    """Import the module of extra ``name``; ``UsageError`` naming the extra when missing."""
    try:
        return importlib.import_module(MODULES.get(name, name))
    except ImportError as error:
        raise UsageError(f'{EXTRAS[name]} needs the {name!r} extra, which is not installed '
                         f"({error}): pip install 'diffdrive_pid[{name}]', or ./bootstrap.sh"
                         ) from None
