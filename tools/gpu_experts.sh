#!/usr/bin/env bash
# Device call: expert success on every suite (50 initial states per task), one JSON per suite in $OUT.
# Usage (after ../shared/gpu/README.md's two-call install): source tools/gpu_install.sh && tools/gpu_experts.sh [suites...]
set -u
export PYTHONPATH=$PWD:${PYTHONPATH:-} PYTHONUNBUFFERED=1
nvidia-smi -L
for s in "${@:-spatial object goal long}"; do
  for suite in $s; do
    t0=$(date +%s)
    python3 -m cli experts --suite "$suite" --episodes-per-task 50 --json > "$OUT/experts-$suite.json" 2> "$OUT/experts-$suite.log"
    echo "$suite rc=$? $(( $(date +%s) - t0 )) s"; python3 -c "import json;r=json.load(open('$OUT/experts-$suite.json'));print(r['success'],r['wall_s'],[round(t['success'],2) for t in r['tasks']]);[print('  task',t['index'],'failed',[(f['init'],f['prim'],f['phase'],f.get('goals_at_end')) for f in t['failed']]) for t in r['tasks'] if t['failed']]" 2>/dev/null || tail -5 "$OUT/experts-$suite.log"
  done
done
# one file for bench/results/experts-<card>.json: {command, card, commit, suites: [...]}
python3 - "$@" <<'PY'
import glob, json, os, subprocess
suites = [json.load(open(p)) for p in sorted(glob.glob(os.path.join(os.environ["OUT"], "experts-*.json")))
          if not p.endswith("combined.json")]
order = ["spatial", "object", "goal", "long"]
suites.sort(key=lambda r: order.index(r["suite"]) if r.get("suite") in order else 9)
card = suites[0]["device"] if suites else "?"
json.dump({"command": "cogvla experts --suite S --episodes-per-task 50 --json (tools/gpu_experts.sh)", "card": card,
           "suites": suites}, open(os.path.join(os.environ["OUT"], "experts-combined.json"), "w"), indent=1)
print("combined", [(r["suite"], r["success"]) for r in suites], card)
PY
