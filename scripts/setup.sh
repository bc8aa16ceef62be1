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
# PyTorch first and pinned, so that no other requirement pulls a different build.
.venv/bin/python -m pip install --quiet "torch==2.14.1" "torchvision==0.29.1"
.venv/bin/python -m pip install --quiet -e ".[test]"
.venv/bin/python -c "import pacp_codec, pacp_training, pacp_eval, pacp_optimizer, compressai" \
  && echo "pacp is set up in .venv (run .venv/bin/pacp --help)"
