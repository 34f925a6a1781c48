#!/usr/bin/env bash
# The install a user does, checked: build a wheel and an sdist, install the wheel into a clean venv (torch pinned
# as bootstrap.sh pins it), and from an empty folder run the demo, a tiny training and an evaluation of a shipped
# model. Fails if any of them fails, or if anything but Python's and numba's caches (__pycache__) was written into
# site-packages. Run by .ci/run after the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
PIP=(--quiet --disable-pip-version-check)
MODEL=${SHIPPED_MODEL:-multisoc_r5h20}

.venv/bin/python -m pip wheel "${PIP[@]}" --no-deps --no-build-isolation -w "$WORK/dist" .
.venv/bin/python -m build --sdist --no-isolation --outdir "$WORK/dist" . > /dev/null
ls "$WORK"/dist/sb3_multisoc-*.whl "$WORK"/dist/sb3_multisoc-*.tar.gz > /dev/null

"$PYTHON" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install "${PIP[@]}" "torch==${TORCH_VERSION:-2.13.0}"
"$WORK/venv/bin/python" -m pip install "${PIP[@]}" "$WORK"/dist/sb3_multisoc-*.whl
SITE=$("$WORK/venv/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
snapshot() { (cd "$SITE" && find . -type f -not -path "*/__pycache__/*" | sort); }
snapshot > "$WORK/before.txt"

mkdir "$WORK/user"
cd "$WORK/user"
"$WORK/venv/bin/sb3-multisoc" --version
"$WORK/venv/bin/sb3-multisoc" configs > /dev/null
"$WORK/venv/bin/sb3-multisoc" demo --episodes 2 --out demo.gif
"$WORK/venv/bin/sb3-multisoc" train --env R2H0-tiny --seed 0 -n 256 --verbose 0
"$WORK/venv/bin/sb3-multisoc" evaluate "$MODEL" --robots 1 --humans 20 --episodes 2 --format json
"$WORK/venv/bin/sb3-multisoc" evaluate "$SITE/sb3_multisoc/pretrained/$MODEL/$MODEL.zip" \
    --robots 1 --humans 5 --episodes 1 > /dev/null
test -f demo.gif && test -f logs/recurrent_ppo/R2H0-tiny_1/R2H0.zip && ls evaluations/*.json > /dev/null

snapshot > "$WORK/after.txt"
if ! diff -u "$WORK/before.txt" "$WORK/after.txt"; then
  echo "check_install: files were written into site-packages (above)" >&2
  exit 1
fi
echo "check_install: wheel and sdist build; the installed package runs from an empty folder and writes only there"
