#!/usr/bin/env bash
# Device call: the README's GPU reference run (cogvla demo --preset gpu-reference: spatial expert demos in
# memory -> tiny trained -> all 500 spatial episodes evaluated) into $OUT/reference, then, time permitting,
# the expert through `cogvla eval` on every suite into $OUT/experts.
# Usage (after ../shared/gpu/README.md's two-call install, with .gpu/a/wheels staged in call 1):
#   source .gpu/b/install.sh && tools/gpu_reference.sh [reference|experts|both]
set -u
export PYTHONPATH=$PWD:${PYTHONPATH:-} PYTHONUNBUFFERED=1
ls /tmp/gpu-stage/wheels/*.whl >/dev/null 2>&1 && python3 -m pip install -q --no-index --no-deps --target /tmp/site /tmp/gpu-stage/wheels/*.whl
nvidia-smi -L
what=${1:-both}
if [[ $what == reference || $what == both ]]; then
  t0=$(date +%s)
  python3 -m cogvla_jax.cli demo --preset gpu-reference --out "$OUT/reference" --quiet > "$OUT/reference.txt" 2> "$OUT/reference.log"
  echo "reference rc=$? $(( $(date +%s) - t0 )) s"; tail -3 "$OUT/reference.txt"; grep -v "^Module" "$OUT/reference.log" | tail -5
  rm -rf "$OUT/reference/run/checkpoints"/*/opt    # keep the parameters, not the optimizer state
fi
if [[ $what == experts || $what == both ]]; then
  t0=$(date +%s)
  python3 -m cogvla_jax.cli eval --policy expert --suites spatial,object,goal,long --episodes-per-task 50 \
    --out "$OUT/experts" --quiet --json > "$OUT/experts.json" 2> "$OUT/experts.log"
  echo "experts rc=$? $(( $(date +%s) - t0 )) s"
  python3 -c "import json;r=json.load(open('$OUT/experts.json'));print(r['success_rate'],r['wall_s'],{s:(v['success_rate'],[round(t['success_rate'],2) for t in v['tasks']]) for s,v in r['suites'].items()})" 2>/dev/null || tail -5 "$OUT/experts.log"
fi
