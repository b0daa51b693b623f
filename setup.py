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

"""ament_python package setup: scripts go to lib/diffdrive_pid, config to share/."""

from glob import glob
import runpy

from setuptools import find_packages, setup

package_name = 'diffdrive_pid'
executables = runpy.run_path(f'{package_name}/executables.py')['EXECUTABLES']

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{package_name}']),
        (f'share/{package_name}', ['package.xml']),
        (f'share/{package_name}/config', glob('config/*.yaml')),
        (f'share/{package_name}/config/presets', glob('config/presets/*.yaml')),
        (f'share/{package_name}/config/scenario_sets', glob('config/scenario_sets/*.yaml')),
        (f'share/{package_name}/config/paths', glob('config/paths/*.yaml')),
        (f'share/{package_name}/config/certified/robust_default',
         glob('config/certified/robust_default/*')),
        (f'share/{package_name}/launch_scripts', glob('launch_scripts/*.py')),
        (f'share/{package_name}/layouts', glob('layouts/*.json') + glob('layouts/*.xml')),
    ],
    # what the executables import; rclpy and the message packages come from ROS 2 (package.xml)
    # or the PyPI wheels (requirements.txt), which pip cannot name portably
    install_requires=['setuptools', 'numpy', 'numba', 'llvmlite', 'pyyaml', 'mcap', 'rosbags',
                      'matplotlib', 'scipy', 'control', 'cma', 'pymoo', 'markdown-it-py'],
    extras_require={'mujoco': ['mujoco'], 'ray': ['ray'], 'live': ['foxglove-sdk'],
                    'all': ['mujoco', 'ray', 'foxglove-sdk']},
    zip_safe=True,
    maintainer='diffdrive_pid maintainers',
    maintainer_email='maintainers@diffdrive-pid.invalid',
    description='PID path tracking for a differential-drive robot, tuned by GA and ABC.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        # each script runs executables.launch, which imports its module (a quiet Ctrl-C)
        'console_scripts': [f'{name} = diffdrive_pid.executables:launch'
                            for name in executables],
    },
)
