"""End-to-end check of the demonstration path, run in one process and reported as JSON.

    python -m train.data.selfcheck --out result.json [--suite spatial --task 0 --episodes 2 --resolution 32]

It writes the same demonstrations twice, once through ``envs.demos`` + ``rlds.write_demos`` and once
through ``cogvla demos`` (the two datasets must be identical), reads them back, runs ``cogvla data
inspect``, and builds batches of the same (episode, step) samples from the disk dataset and from
the in-memory source made of the same rollouts. The commands run as a user runs them, in their own
processes (``python -m cli``: the entry point sits above this package). The test
suite runs it in a subprocess with XLA's default optimisation (MJX steps ~60x slower at the level
the model tests use) and checks the JSON (tests/test_data.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def run(workdir: str, suite: str = "spatial", task: int = 0, episodes: int = 2, resolution: int = 32) -> dict:
    from cogvla_jax.tokenizer import ByteTokenizer
    from envs.demos import collect_demos, init_ids_for
    from envs.env import make_env
    from train.data import memory, rlds
    from train.data.loader import Loader, LoaderConfig

    out: dict = {"suite": suite, "task": task, "episodes": episodes, "resolution": resolution}
    t0 = time.perf_counter()
    d1, d2 = os.path.join(workdir, "run1"), os.path.join(workdir, "run2")
    # run 1 through the library (its Demos also feed the in-memory source), run 2 through the CLI
    env = make_env(suite, physics="auto", resolution=resolution)
    iids = init_ids_for(episodes, 0, split="train")
    demos = collect_demos(env, np.full(len(iids), task, np.int32), iids, progress=False)
    rlds.write_demos(demos, d1)
    base = ["demos", "--suite", suite, "--tasks", str(task), "--episodes-per-task", str(episodes),
            "--resolution", str(resolution), "--physics", "auto", "--quiet"]
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

    def cogvla(*argv: str) -> subprocess.CompletedProcess:     # its stderr goes to this check's log
        return subprocess.run([sys.executable, "-m", "cli", *argv], cwd=root, stdout=subprocess.PIPE, text=True)

    runs = [cogvla(*base, "--out", d2), cogvla(*base, "--out", d1),      # the second refuses to overwrite
            cogvla("data", "inspect", d2)]
    out["rc"], out["rc_exists"], out["rc_inspect"] = (r.returncode for r in runs)
    out["stdout"] = "".join(r.stdout for r in runs)
    out["wall_demos_s"] = round(time.perf_counter() - t0, 1)
    e1, e2 = rlds.open_dataset(d1), rlds.open_dataset(d2)
    out["files"] = sorted(os.listdir(os.path.join(d2, "1.0.0")))
    out["leftovers"] = sorted(n for n in os.listdir(workdir) if n.startswith("."))
    with open(os.path.join(d2, "1.0.0", "summary.json")) as f:
        out["summary"] = json.load(f)
    same = e1.file_path == e2.file_path and (e1.lengths == e2.lengths).all()
    for k in ("action", "state", "joint_state"):
        same = same and np.array_equal(getattr(e1, k), getattr(e2, k))
    for c in ("image", "wrist_image"):
        same = same and e1.images[c].encoded == e2.images[c].encoded
    out["deterministic"] = bool(same)
    out["disk"] = {"name": e1.name, "lengths": e1.lengths.tolist(), "file_path": e1.file_path,
                   "instruction": e1.instruction}
    mem = memory.from_demos(demos, name=e1.name)
    out["memory"] = {"lengths": mem.lengths.tolist(), "file_path": mem.file_path}
    cfg = LoaderConfig(batch_size=8, chunk=8, image_size=resolution, augment=False, shuffle=False,
                       max_prompt_tokens=160)
    tok = ByteTokenizer()
    ld, lm = Loader(e1, cfg, tok), Loader(mem, cfg, tok, statistics={e1.name: e1.statistics})
    # the same (episode, step) samples from both: every 3rd chunk start of every episode
    pairs = []
    for e, fp in enumerate(e1.file_path):
        m = mem.file_path.index(fp)
        for t in range(0, int(e1.lengths[e]) - cfg.chunk + 1, 3):
            pairs.append((int(e1.starts[e]) + t, int(mem.starts[m]) + t))
    n = -(-len(pairs) // cfg.batch_size) * cfg.batch_size      # pad to whole batches with repeats
    pairs = (pairs * cfg.batch_size)[:n]
    diffs = {"actions": 0.0, "proprio": 0.0, "tokens_equal": True, "mask_equal": True, "image_mean_abs": 0.0,
             "image_max_abs": 0}
    zeros = np.zeros(cfg.batch_size, np.int64)
    for lo in range(0, len(pairs), cfg.batch_size):
        p = np.asarray(pairs[lo:lo + cfg.batch_size])
        bd, bm = ld.make_batch(zeros, p[:, 0], 0), lm.make_batch(zeros, p[:, 1], 0)
        diffs["actions"] = max(diffs["actions"], float(np.abs(np.asarray(bd.actions.values) - np.asarray(bm.actions.values)).max()))
        diffs["proprio"] = max(diffs["proprio"], float(np.abs(np.asarray(bd.observation.proprio) - np.asarray(bm.observation.proprio)).max()))
        diffs["tokens_equal"] &= bool(np.array_equal(bd.observation.prompt_tokens, bm.observation.prompt_tokens))
        diffs["mask_equal"] &= bool(np.array_equal(bd.observation.prompt_mask, bm.observation.prompt_mask))
        di = np.abs(np.asarray(bd.observation.images, np.int16) - np.asarray(bm.observation.images, np.int16))
        diffs["image_mean_abs"] = max(diffs["image_mean_abs"], float(di.mean()))
        diffs["image_max_abs"] = max(diffs["image_max_abs"], int(di.max()))
    diffs["samples"] = len(pairs)
    diffs["image_std"] = float(np.asarray(bm.observation.images).std())
    out["agreement"] = diffs
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.data.selfcheck")
    p.add_argument("--out", required=True)
    p.add_argument("--suite", default="spatial")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--resolution", type=int, default=32)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="cogvla-data-selfcheck-") as d:
        try:
            r = run(d, a.suite, a.task, a.episodes, a.resolution)
        except Exception as e:  # noqa: BLE001 - reported to the test, which fails with the message
            import traceback
            r = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    from train.data.stats import write_json_atomic
    write_json_atomic(a.out, r)
    return 0 if "error" not in r else 1


if __name__ == "__main__":
    sys.exit(main())
