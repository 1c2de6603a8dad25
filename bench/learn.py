"""The learning results (issue "Policies that learn"): a from-scratch run's training and its score
on the held-out evaluation states, per suite and per task, into ``bench/results/learn-<card>.json``.

    python -m bench.learn --suite spatial --train OUT1 [--train OUT2 ...] --eval OUT3 \
        --command "tools/gpu_learn.sh train 500 small spatial 50 10000 64; ... eval spatial" \
        --commit c7c6b7c [--out bench/results/learn-<card>.json] [--json]

Each ``--train`` folder is what one ``tools/gpu_learn.sh train|resume`` device call returned under
$OUT: run.json, metrics.jsonl, train.log and the stage's own wall time (stage.json, or the
``train rc=... total S s`` line of the call's output, saved as output_tail.txt). ``--eval`` is the
folder of the ``eval`` call: eval.json (``cogvla eval --json``). The training and evaluation are
not rerun here: this assembles what the device calls measured, so that every number in the JSON
names the call, card and commit it came from. A result for another suite already in ``--out`` is
kept (one file per card, one entry per suite); the README's table is ``--table``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys

from bench import default_out

# the targets on the 50 held-out initial states per task
TARGETS = {"spatial": 0.90, "object": 0.90, "goal": 0.85, "long": 0.70}
# the budget for demonstrations plus training of one suite on one GPU
BUDGET_S = 15 * 60


class LearnInputError(ValueError):
    """A device call's folder lacks a file or holds one of the wrong form; the message names it."""


def _read_json(path: str, what: str) -> dict:
    if not os.path.isfile(path):
        raise LearnInputError(f"{what}: {path} is missing")
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise LearnInputError(f"{what}: {path} is not JSON ({e})") from None


def _stage_wall(folder: str) -> float | None:
    """The train stage's wall seconds (rollouts, rendering, compile and training) of one call."""
    st = os.path.join(folder, "stage.json")
    if os.path.isfile(st):
        return float(_read_json(st, "--train")["wall_s"])
    for name in ("output_tail.txt", "train-stage.txt"):
        p = os.path.join(folder, name)
        if os.path.isfile(p):
            m = re.search(r"train rc=\d+ total ([0-9.]+) s", open(p).read())
            if m:
                return float(m.group(1))
    return None


def _metrics(path: str) -> list[dict]:
    if not os.path.isfile(path):
        raise LearnInputError(f"--train: {path} is missing (the trainer's metrics.jsonl)")
    rows = []
    for i, line in enumerate(open(path)):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                raise LearnInputError(f"--train: {path} line {i + 1} is not JSON") from None
    return rows


def _log_seconds(folder: str) -> dict:
    """Rollout and rendering seconds from the trainer's progress bars in train.log, where present."""
    p = os.path.join(folder, "train.log")
    out = {}
    if not os.path.isfile(p):
        return out
    text = open(p, errors="replace").read().replace("\r", "\n")
    for key, pat in (("rollouts_s", r"expert rollouts: 100%.*?\[(\d+):(\d+)"), ("rendering_s", r"rendering: 100%.*?\[(\d+):(\d+)"),
                     ("compile_s", r"step compiled in ([0-9.]+) s")):
        m = re.findall(pat, text)
        if m:
            last = m[-1]
            out[key] = float(last) if isinstance(last, str) else 60.0 * int(last[0]) + int(last[1])
    return out


def selection(val_dir: str, suite: str, chosen: dict) -> dict:
    """How the scored checkpoint was chosen: every ``val-<step>[-<weights>].json`` (``cogvla eval
    --split val --json``) in ``val_dir``, and whether the chosen one (the eval's policy step and
    weights) has the best validation score among them (ties: the later step)."""
    if not os.path.isdir(val_dir):
        raise LearnInputError(f"--val: {val_dir} is not a folder")
    cands = []
    for name in sorted(os.listdir(val_dir)):
        m = re.fullmatch(r"val-(\d+)(?:-(ema|raw))?\.json", name)
        if not m:
            continue
        r = _read_json(os.path.join(val_dir, name), "--val")
        if r.get("protocol", {}).get("split") != "val" or suite not in r.get("suites", {}):
            raise LearnInputError(f"--val: {val_dir}/{name} is not a validation-split report of {suite!r} "
                                  f"(protocol.split {r.get('protocol', {}).get('split')!r})")
        s = r["suites"][suite]
        cands.append({"step": int(m.group(1)), "weights": r.get("policy", {}).get("weights") or m.group(2) or "auto",
                      "success_rate": s["success_rate"], "ci95": s["ci95"], "successes": s["successes"],
                      "episodes": s["episodes"], "episodes_per_task": r.get("protocol", {}).get("episodes_per_task")})
    if not cands:
        raise LearnInputError(f"--val: {val_dir} holds no val-<step>[-<weights>].json")
    best = max(cands, key=lambda c: (c["success_rate"], c["step"]))
    pick = {"step": chosen.get("step"), "weights": chosen.get("weights") or "auto"}
    return {"split": "val", "candidates": sorted(cands, key=lambda c: (c["step"], c["weights"])), "chosen": pick,
            "chosen_is_best_on_val": (best["step"], best["weights"]) == (pick["step"], pick["weights"])}


def assemble(suite: str, train_dirs: list[str], eval_dir: str, command: str, commit: str, val_dir: str | None = None) -> dict:
    if suite not in TARGETS:
        raise LearnInputError(f"--suite must be one of {sorted(TARGETS)}; got {suite!r}")
    if not train_dirs:
        raise LearnInputError("--train: give at least one folder of a train (or resume) device call")
    run = _read_json(os.path.join(train_dirs[-1], "run.json"), "--train")
    metrics = _metrics(os.path.join(train_dirs[-1], "metrics.jsonl"))   # appended across resumes
    ev = _read_json(os.path.join(eval_dir, "eval.json"), "--eval")
    if suite not in ev.get("suites", {}):
        raise LearnInputError(f"--eval: {eval_dir}/eval.json has no suite {suite!r} (it has {sorted(ev.get('suites', {}))})")
    s = ev["suites"][suite]
    cfg, tcfg = run["config"]["model"], run["config"]["train"]
    walls = [_stage_wall(d) for d in train_dirs]
    step = ev.get("policy", {}).get("step")
    steady = [m["step_time_s"] for m in metrics[len(metrics) // 10:] if "step_time_s" in m] or \
             [m["step_time_s"] for m in metrics if "step_time_s" in m]
    train_wall = sum(walls) if all(w is not None for w in walls) else None
    logs = [_log_seconds(d) for d in train_dirs]
    res = {
        "suite": suite, "card": ev.get("device") or run.get("device"), "commit": commit, "command": command,
        "config": cfg.get("name"), "parameters": run.get("parameters"),
        "recipe": {"steps_planned": tcfg.get("steps"), "batch_size": tcfg.get("batch_size"),
                   "lr": tcfg.get("optim", {}).get("lr"), "warmup_steps": tcfg.get("optim", {}).get("warmup_steps"),
                   "weight_decay": tcfg.get("optim", {}).get("weight_decay"), "augment": tcfg.get("augment"),
                   "mode": tcfg.get("mode"), "seed": tcfg.get("seed"),
                   # train.time_budget_s: where the schedule was made to end, and the pace it was set from
                   "time_budget_s": tcfg.get("time_budget_s"), "schedule": run.get("schedule")},
        "data": run.get("data"),
        "train": {"steps_done": step, "device_calls": len(train_dirs), "stage_wall_s": walls,
                  "wall_s": train_wall, "within_budget": (train_wall <= BUDGET_S) if train_wall is not None else None,
                  "budget_s": BUDGET_S, "per_call": logs,
                  "median_step_s": statistics.median(steady) if steady else None,
                  "median_samples_per_s": statistics.median([m["samples_per_s"] for m in metrics if "samples_per_s" in m])
                  if metrics else None,
                  "loss_first": metrics[0].get("loss") if metrics else None,
                  "loss_last": metrics[-1].get("loss") if metrics else None,
                  "last_logged_step": metrics[-1].get("step") if metrics else None},
        "eval": {"split": "eval", "episodes_per_task": ev.get("protocol", {}).get("episodes_per_task"),
                 "init_ids": ev.get("protocol", {}).get("init_ids"),
                 "physics": ev.get("physics"), "resolution": ev.get("resolution"), "wall_s": ev.get("wall_s"),
                 "policy": ev.get("policy")},
        "success_rate": s["success_rate"], "ci95": s["ci95"], "successes": s["successes"], "episodes": s["episodes"],
        "target": TARGETS[suite], "met": bool(s["success_rate"] >= TARGETS[suite]),
        "tasks": [{k: t[k] for k in ("index", "instruction", "success_rate", "ci95", "successes", "episodes", "mean_length")}
                  for t in s["tasks"]],
    }
    if val_dir is not None:
        res["selection"] = selection(val_dir, suite, ev.get("policy", {}))
    return res


def merge(out: str, res: dict) -> dict:
    """The card's file with this suite's entry replaced (other suites kept; the entry it replaces
    moves to ``history``)."""
    old = _read_json(out, "--out") if os.path.isfile(out) else {}
    if old.get("card") not in (None, res["card"]):
        raise LearnInputError(f"--out: {out} holds results of card {old.get('card')!r}, not {res['card']!r}")
    doc = {"bench": "learn", "card": res["card"], "suites": dict(old.get("suites", {}))}
    history = list(old.get("history", []))
    prev = doc["suites"].get(res["suite"])
    if prev is not None and prev != res:
        history.append(prev)            # an earlier run of this suite stays on record, newest last
    if history:
        doc["history"] = history
    doc["suites"][res["suite"]] = res
    return doc


def table(doc: dict) -> str:
    lines = [f"learn ({doc['card']}): held-out initial states, 95% Wilson intervals",
             "| suite | config | steps | demos + training | success | target |", "|---|---|---|---|---|---|"]
    for name in ("spatial", "object", "goal", "long"):
        r = doc["suites"].get(name)
        if r is None:
            continue
        w = r["train"]["wall_s"]
        lines.append(f"| {name} | {r['config']} | {r['train']['steps_done']} | {'?' if w is None else f'{w / 60:.1f} min'} | "
                     f"{100 * r['success_rate']:.1f}% [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}] "
                     f"({r['successes']}/{r['episodes']}) | {100 * r['target']:.0f}% {'met' if r['met'] else 'missed'} |")
    for name, r in doc["suites"].items():
        lines.append(f"{name} per task: " + ", ".join(f"{t['index']}: {t['successes']}/{t['episodes']}" for t in r["tasks"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.learn", description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite")
    ap.add_argument("--train", action="append", default=[], help="a train/resume device call's returned folder (in order)")
    ap.add_argument("--eval", dest="eval_dir", help="the eval device call's returned folder")
    ap.add_argument("--val", dest="val_dir", default=None,
                    help="the folder of the validation-split reports the checkpoint was chosen on (val-<step>[-<weights>].json)")
    ap.add_argument("--command", default="", help="the device commands that produced the folders")
    ap.add_argument("--commit", default="", help="the commit the device ran (tools/gpu_learn.sh runs a frozen tarball)")
    ap.add_argument("--out", default=None, help="default bench/results/learn-<card>.json")
    ap.add_argument("--table", default=None, metavar="JSON", help="print the table of an existing learn JSON and exit")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.table:
            print(table(_read_json(a.table, "--table")))
            return 0
        if not (a.suite and a.eval_dir and a.commit):
            raise LearnInputError("give --suite, --train (one or more), --eval and --commit (or --table JSON)")
        res = assemble(a.suite, a.train, a.eval_dir, a.command, a.commit, a.val_dir)
    except LearnInputError as e:
        print(f"bench.learn: {e}", file=sys.stderr)
        return 2
    from runtime.atomic import write_json

    out = a.out or default_out("learn", res["card"])
    doc = merge(out, res)
    write_json(out, doc)
    print(json.dumps(doc, indent=1) if a.json else table(doc))
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
