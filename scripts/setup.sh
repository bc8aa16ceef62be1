#!/usr/bin/env bash
# Creates .venv in the repository root (if needed) and installs pacp with its
# test tools. Needs only Python 3.11 and pip. Safe to run again: it only
# installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
# PyTorch's x86_64 build is a CUDA build: with its NVIDIA libraries it takes about 6.4 GB in the
# venv. Refuse before installing anything when the disk cannot hold it, rather than leave a
# half-installed venv behind pip's "No space left on device".
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  need_kb=$((6600 * 1024))
  free_kb=$(df -Pk .venv | awk 'NR == 2 {print $4}')
  if [ "$free_kb" -lt "$need_kb" ]; then
    echo "scripts/setup.sh: PyTorch needs about 6.6 GB in .venv, but only $((free_kb / 1024)) MB are free there; free some space and run it again" >&2
    exit 1
  fi
fi
# PyTorch first and pinned, so that no other requirement pulls a different build. pacp itself does not
# import torchvision (only scripts/bench_codec.py's CompressAI reference model does); CompressAI requires it,
# and pinning it here keeps that requirement from pulling another PyTorch.
.venv/bin/python -m pip install --quiet "torch==2.14.1" "torchvision==0.29.1"
.venv/bin/python -m pip install --quiet -e ".[test]"
# -W: torch_geometric, which CompressAI imports, warns that torch.jit.script is deprecated.
# pacp_codec.context_kernels: the context coder's kernels are compiled here, once (numba's cache, ~14 s),
# not in the first command that codes an image.
.venv/bin/python -W "ignore::FutureWarning" -c "import pacp_codec.context_kernels, pacp_cli, pacp_training, pacp_eval, pacp_optimizer, pacp_pipeline, compressai" \
  && echo "pacp is set up in .venv (run .venv/bin/pacp --help)"
