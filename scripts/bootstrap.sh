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
