#!/usr/bin/env bash
# Device calls for a named ablation grid (issue 25: cogvla grid --preset paper-small), which takes
# hours of GPU time, across calls and sessions: the grid writes one small file per finished cell
# (cells/<variant>-seed<k>.json), and every call returns the cells finished so far. Commit them into
# bench/results/grid-<preset>-<card>/cells/ (tools/gpu_grid.sh keep ...); the next session's grid
# starts from them and skips them.
#
# After the install (tools/gpu_install.sh, as for tools/gpu_learn.sh):
#   source tools/gpu_install.sh && WAIT=540 tools/gpu_grid.sh bg paper-small CELLS_DIR
#   WAIT=540 tools/gpu_grid.sh wait        (later calls on the same warm machine, within 30 s of the last)
# CELLS_DIR: the committed cells of this preset and card (bench/results/grid-small-NVIDIA-H200/cells),
# copied into the grid's folder before it starts. Each call copies every cell file the grid has
# written into $OUT (at most 8 files come back from a call: a call returns the newest 7, and
# progress.txt).
# Locally, after each call:   tools/gpu_grid.sh keep /work/.device/N bench/results/grid-small-NVIDIA-H200
# When every cell is in:      cogvla grid --preset paper-small --out bench/results/grid-small-NVIDIA-H200
# (no training: every cell is skipped by its file; it writes grid.json, grid.md and grid.png).
#
# A cell takes about 7.8 min on an H200 by run 7's pace (eval/grid.py, PRESETS); the demonstrations
# (about 170 s) are rolled out once per machine. A cell cut off when the machine goes back is lost
# and reruns from its start next time.
set -u
case ${1:-} in
bg|wait)
  if [[ $1 == bg ]]; then
    preset=${2:?gpu_grid.sh bg PRESET [CELLS_DIR]}
    rm -rf /tmp/grid-out && mkdir -p /tmp/grid-out /tmp/grid/cells
    if [[ -n ${3:-} && -d $3 ]]; then cp "$3"/*.json /tmp/grid/cells/ 2>/dev/null; fi
    echo "gpu_grid.sh bg: $(ls /tmp/grid/cells | wc -l) cells already done"
    setsid bash -c 'echo $$ > /tmp/grid-out/pid; exec python3 -m cli grid --preset "$0" --out /tmp/grid --quiet' "$preset" \
      > /tmp/grid-out/grid.log 2>&1 < /dev/null &
    sleep 2
  fi
  [[ -f /tmp/grid-out/pid ]] || { echo "gpu_grid.sh wait: no background grid (bg first, on this warm machine)" >&2; exit 1; }
  deadline=$(( $(date +%s) + ${WAIT:-540} ))
  while kill -0 "$(cat /tmp/grid-out/pid)" 2> /dev/null && (( $(date +%s) < deadline )); do sleep 5; done
  if kill -0 "$(cat /tmp/grid-out/pid)" 2> /dev/null; then state="still running"; else state="ended"; fi
  tr '\r' '\n' < /tmp/grid-out/grid.log | grep -E "^\[[0-9]+/[0-9]+\]|Error|error|grid:" | tail -12 > "$OUT/progress.txt"
  echo "gpu_grid.sh: the grid $state; $(ls /tmp/grid/cells | wc -l) cells done"; cat "$OUT/progress.txt"
  # the newest 7 cell files (a call returns 8 files at most, progress.txt being one)
  ls -t /tmp/grid/cells/*.json 2> /dev/null | head -7 | xargs -r cp -t "$OUT/"
  [[ $state == ended && -f /tmp/grid/grid.json ]] && tail -40 /tmp/grid/grid.md
  ;;
keep)
  # keep RETURNED_DIR RESULTS_DIR: the cell files a call returned, into RESULTS_DIR/cells (a cell
  # already there is kept unless the returned one differs, which is reported)
  src=${2:?gpu_grid.sh keep RETURNED_DIR RESULTS_DIR} dst=${3:?gpu_grid.sh keep RETURNED_DIR RESULTS_DIR}
  mkdir -p "$dst/cells"
  for f in "$src"/*-seed*.json; do
    [[ -f $f ]] || continue
    t=$dst/cells/$(basename "$f")
    if [[ -f $t ]] && ! cmp -s "$f" "$t"; then echo "gpu_grid.sh keep: $(basename "$f") differs from the one kept; kept the old one" >&2; continue; fi
    cp "$f" "$t" && chmod u+w "$t" && echo "kept $(basename "$f")"
  done
  ;;
*)
  echo "usage: tools/gpu_grid.sh bg PRESET [CELLS_DIR] | wait | keep RETURNED_DIR RESULTS_DIR" >&2; exit 2
  ;;
esac
