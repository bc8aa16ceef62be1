#!/usr/bin/env bash
# Prepares a GPU training run for the project's device machine, which has PyTorch but not
# CompressAI, no network, and takes at most 64 MiB of working tree: writes
#   .whl/          cp312 wheels of CompressAI 1.2.8 and pytorch-msssim (its other needs are there)
#   .device_data/  the first training images of TRAIN that fit in DATA_MB, and 8 of VAL
# Both folders are git-ignored; name them in the run's `carry`. Usage:
#   bash scripts/device_prepare.sh [TRAIN] [VAL]      (defaults: ../shared/data/cid22/{train,val})
set -euo pipefail
cd "$(dirname "$0")/.."
TRAIN=${1:-../shared/data/cid22/train}
VAL=${2:-../shared/data/cid22/val}
DATA_MB=${DATA_MB:-34}  # with the repository (17 MiB) under the 64 MiB the device machine takes
[ -d "$TRAIN" ] || { echo "error: $TRAIN: no such folder" >&2; exit 2; }
[ -d "$VAL" ] || { echo "error: $VAL: no such folder" >&2; exit 2; }
rm -rf .whl .device_data
mkdir -p .whl .device_data/train .device_data/val
.venv/bin/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  $(for n in 17 24 27 28 31 34 35; do echo --platform manylinux_2_${n}_x86_64; done) \
  -d .whl compressai==1.2.8 pytorch-msssim==1.0.0 2>&1 | grep -v "^WARNING: Location" || true
[ "$(ls .whl | wc -l)" = 2 ] || { echo "error: could not download the two wheels" >&2; exit 1; }
budget=$((DATA_MB * 1024 * 1024)); used=0; n=0
for f in $(ls "$TRAIN" | sort); do
  size=$(stat -c %s "$TRAIN/$f")
  [ $((used + size)) -gt $budget ] && break
  cp "$TRAIN/$f" .device_data/train/; used=$((used + size)); n=$((n + 1))
done
ls "$VAL" | sort | head -8 | while read -r f; do cp "$VAL/$f" .device_data/val/; done
echo "prepared: $n training images ($((used / 1048576)) MiB), $(ls .device_data/val | wc -l) validation images,"
echo "wheels: $(ls .whl | tr '\n' ' ')"
echo "total to carry: $(du -sm .whl .device_data | awk '{s += $1} END {print s}') MiB (+ the repository)"
