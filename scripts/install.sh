#!/usr/bin/env bash
# Install torch-manifold for development: CPU torch first (a bare "torch" requirement would pull a
# multi-GB CUDA build), then the package with its dev extra, then theseus-ai for the theseus adapter.
# Set TM_SKIP_THESEUS=1 to skip the theseus step (its adapter tests are then skipped). Last, the compiled loops are
# built into numba's cache (torch-manifold warmup), so the first call after the install is not a compile.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[dev]"
if [ "${TM_SKIP_THESEUS:-0}" != "1" ] && ! python -c "import theseus" 2>/dev/null; then
  # theseus-ai needs scikit-sparse, which needs SuiteSparse headers; 0.4.16 builds against SuiteSparse 5/6
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
    dpkg -s libsuitesparse-dev >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq libsuitesparse-dev; }
  fi
  python -m pip install -q "scikit-sparse==0.4.16"
  python -m pip install -q --no-build-isolation "theseus-ai>=0.2"
fi
python -c "import torch_manifold, torch; print('torch-manifold', torch_manifold.__version__, 'on torch', torch.__version__)"
# compile the numba loops once, into numba's cache, so that no first call of a user (or of the tests) pays for it
python -m torch_manifold warmup
