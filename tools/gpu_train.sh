#!/usr/bin/env bash
# Device call: `cogvla train` of tiny on in-memory spatial expert demos; the run's logs into $OUT.
# Usage (after ../shared/gpu/README.md's two-call install, with .gpu/wheels staged in call 1):
#   source tools/gpu_install.sh && tools/gpu_train.sh [STEPS] [BATCH] [EPISODES_PER_TASK]
set -u
export PYTHONPATH=$PWD:${PYTHONPATH:-} PYTHONUNBUFFERED=1
ls /tmp/gpu-stage/wheels/*.whl >/dev/null 2>&1 && python3 -m pip install -q --no-index --no-deps --target /tmp/site /tmp/gpu-stage/wheels/*.whl
steps=${1:-2000} batch=${2:-32} ept=${3:-5}
t0=$(date +%s)
python3 -m cli train --config tiny --in-memory spatial --episodes-per-task "$ept" --steps "$steps" \
  --batch-size "$batch" --out "$OUT/run-tiny" --set train.keep=1 --quiet --json > "$OUT/train-summary.json" 2> "$OUT/train.log"
echo "train rc=$? $(( $(date +%s) - t0 )) s"; tail -4 "$OUT/train.log"
python3 -m cli plot-train "$OUT/run-tiny" --out "$OUT/loss.png" 2>&1 | tail -1
