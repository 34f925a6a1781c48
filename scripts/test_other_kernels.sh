#!/usr/bin/env bash
# Rerun the tests marked `exact` (they compare runs bit for bit, or against a committed fixture) under another
# selection of CPU kernels than this machine's own: numba compiled for a generic x86-64 (no AVX), PyTorch's default
# (non-vectorised) kernels and oneDNN / MKL limited to SSE4, numpy without its runtime-dispatched SIMD. A test that
# only holds on the CPU it was written on fails here too, on the developer's machine, before a user's machine does.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
# numpy refuses to disable a feature the CPU lacks: only those found here, beyond the build's baseline
NPY_DISABLE_CPU_FEATURES="$("$PY" -c 'from numpy._core._multiarray_umath import __cpu_features__ as f, __cpu_dispatch__ as d
print(" ".join(x for x in d if f.get(x)))')"
export NPY_DISABLE_CPU_FEATURES
case "$(uname -m)" in
  x86_64) export NUMBA_CPU_NAME=generic ATEN_CPU_CAPABILITY=default DNNL_MAX_CPU_ISA=SSE41 MKL_ENABLE_INSTRUCTIONS=SSE4_2 ;;
  *) export NUMBA_CPU_NAME=generic ATEN_CPU_CAPABILITY=default ;;
esac
echo "exact tests under NUMBA_CPU_NAME=$NUMBA_CPU_NAME ATEN_CPU_CAPABILITY=$ATEN_CPU_CAPABILITY" \
     "NPY_DISABLE_CPU_FEATURES='$NPY_DISABLE_CPU_FEATURES'"
"$PY" -m pytest -q -m exact -p no:cacheprovider "$@"
