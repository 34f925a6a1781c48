#!/usr/bin/env bash
# Create (or reuse) .venv and install sb3-multisoc with its dev extras. Idempotent.
# torch is pinned here, not in the package metadata: 2.13.0 is the CPU build this project is tested with,
# and pinning it first stops pip from pulling a multi-GB CUDA build where a CPU wheel is available.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
PIP=(.venv/bin/python -m pip install --quiet --disable-pip-version-check)
"${PIP[@]}" "torch==${TORCH_VERSION:-2.13.0}"
# the dev extra has every test dependency, pyrvo (RVO2, the ORCA oracle) included: `pip install -e '.[dev]'` in an
# environment of your own installs the same
"${PIP[@]}" -e ".[dev]"
# JuPedSim (human.policy: jupedsim) without its viewer: the wheel declares PySide6 and VTK (over a gigabyte), which only
# its visualiser imports, so it goes in without its declared dependencies, and its simulation core's runtime ones
# (numpy is already here) after it; pinned, as the extra in setup.cfg is
"${PIP[@]}" --no-deps "jupedsim==1.4.2"
"${PIP[@]}" "shapely>=2.0,<3" "deprecated~=1.2.18"
