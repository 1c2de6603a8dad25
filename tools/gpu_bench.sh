#!/usr/bin/env bash
# Device call: the sim benchmark and one picture per suite, into $OUT.
set -u
export PYTHONPATH=$PWD:${PYTHONPATH:-} PYTHONUNBUFFERED=1
nvidia-smi -L
python3 -m cli bench sim --out "$OUT/sim.json" 2>&1 | tail -8
for s in spatial object goal long; do python3 -m cli render --suite "$s" --resolution 256 --out "$OUT/$s.png" 2>&1 | tail -1; done
