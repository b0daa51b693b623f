#!/usr/bin/env bash
# Copyright 2026 The diffdrive_pid Authors
# Licensed under the Apache License, Version 2.0 (see LICENSE).
#
# Set up .venv (ROS 2 Jazzy wheels from PyPI, numpy, numba, mcap, the package), compile the
# numba kernels and run the main job: `tuner --algo abc` with its defaults. Extra arguments go
# to the tuner.
set -euo pipefail
cd "$(dirname "$0")"
python=${PYTHON:-python3}
if ! "$python" -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))'; then
  echo "bootstrap.sh: needs Python 3.11 to 3.13 (the ROS 2 Jazzy wheels), got $("$python" -V 2>&1)" >&2
  exit 2
fi
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
.venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
export HOME=${HOME:-$PWD}
# Compile the numba kernels into their cache now (under a minute, once per checkout and
# sources), so that the main job, the tests and every later process load them.
.venv/bin/python -m diffdrive_pid.core.warm_up
exec .venv/bin/python -m diffdrive_pid tuner --algo abc "$@"
