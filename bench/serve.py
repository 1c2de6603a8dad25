"""What the policy server (``cogvla serve``, eval/serve.py) adds to a policy's latency on loopback.

    python -m bench.serve [--queries 200] [--size 28] [--out bench/results/serve-<device>.json]

A tiny checkpoint (the tiny config trained for two steps by the trainer on synthetic episodes,
as eval/selfcheck.py makes it) is queried one observation at a time, the way openpi's
``WebsocketClientPolicy`` queries: in process through ``CheckpointPolicy``, then through a
``cogvla serve`` in its own process on 127.0.0.1 with ``RemotePolicy``, after both have compiled. The overhead is
the difference of the median round trips; the server's own inference time (``server_timing``)
is reported beside it, and the round trip of the protocol alone (a policy that returns a constant
chunk). The issue's target: at most 2 ms.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import threading
import tempfile
import time

import numpy as np

TARGET_MS = 2.0


def _median_ms(xs):
    return 1e3 * statistics.median(xs)


def run(queries: int = 200, size: int = 28) -> dict:
    from eval.policy import CheckpointPolicy, PolicyInput
    from eval.remote import RemotePolicy
    from eval.selfcheck import CKPT_RES, tiny_run

    if size != CKPT_RES:
        raise ValueError(f"--size: the tiny checkpoint here is built at {CKPT_RES} pixels; got {size}")
    root = tempfile.mkdtemp(prefix="cogvla-bench-serve-")
    run_dir = tiny_run(root)
    policy = CheckpointPolicy.from_dir(run_dir)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (1, 2, size, size, 3), dtype=np.uint8)
    state = rng.normal(size=(1, 8)).astype(np.float32)
    prompt = ["put the black bowl on the plate"]
    local = lambda: np.asarray(policy(frames, state, prompt))   # noqa: E731
    # the server in its own process, as deployed (in one process the two would share the GIL)
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--ckpt", run_dir, "--port", "0",
                             "--max-batch", "1"], stderr=subprocess.PIPE, text=True)
    try:
        port = None
        for line in proc.stderr:
            m = re.search(r"on ws://127\.0\.0\.1:(\d+)", line)
            if m:
                port = int(m.group(1))
                break
        if port is None:
            raise RuntimeError(f"cogvla serve exited (rc {proc.wait()}) before serving")
        threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()   # keep its pipe drained
        remote = RemotePolicy(f"127.0.0.1:{port}")
        inp = PolicyInput(frames=frames, state=state, instructions=prompt, task_ids=np.zeros(1, int), env_state=None)
        want = local()
        got = np.asarray(remote.act(inp))        # both compiled from here on
        if not np.allclose(got, want, atol=1e-6):
            raise AssertionError(f"the server's chunk differs from the in-process one by {np.abs(got - want).max()}")
        t_local, t_remote, infer = [], [], []
        for _ in range(queries):                 # interleaved, so that load affects both alike
            t0 = time.perf_counter()
            local()
            t1 = time.perf_counter()
            remote.act(inp)
            t2 = time.perf_counter()
            t_local.append(t1 - t0)
            t_remote.append(t2 - t1)
            infer.append(remote.last_timing["infer_ms"])
        remote.close()
    finally:
        proc.terminate()
        proc.wait(30)
    # the protocol alone: a policy that returns a constant chunk, served from a thread of this process
    from eval.serve import PolicyServer

    zero = np.zeros((1, policy.chunk, 7), np.float32)
    srv = PolicyServer(lambda f, s, i: zero, policy.chunk, port=0, max_batch=1)
    srv.start()
    try:
        bare = RemotePolicy(f"127.0.0.1:{srv.port}")
        bare.act(inp)
        t_bare = []
        for _ in range(queries):
            t0 = time.perf_counter()
            bare.act(inp)
            t_bare.append(time.perf_counter() - t0)
        bare.close()
    finally:
        srv.stop()
    from runtime.provenance import commit, device_name

    over = _median_ms(t_remote) - _median_ms(t_local)
    return {"bench": "serve", "device": device_name(), "commit": commit(), "queries": queries,
            "image_size": size, "policy": "tiny (2 training steps, CheckpointPolicy)",
            "in_process_ms_median": _median_ms(t_local), "remote_ms_median": _median_ms(t_remote),
            "remote_ms_p90": 1e3 * sorted(t_remote)[int(0.9 * queries)],
            "server_infer_ms_median": statistics.median(infer), "server": "cogvla serve in a subprocess, loopback",
            "protocol_only_ms_median": _median_ms(t_bare), "overhead_ms_median": over, "target_ms": TARGET_MS, "met": bool(over <= TARGET_MS)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.serve", description=__doc__.split("\n\n")[0])
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--size", type=int, default=28)
    ap.add_argument("--out", default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.queries < 10:
        print("bench.serve: --queries must be at least 10", file=sys.stderr)
        return 2
    res = run(a.queries, a.size)
    from bench import default_out
    from runtime.atomic import write_json

    out = a.out or default_out("serve", res["device"])
    write_json(out, res)
    if a.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"serve ({res['device']}, commit {res['commit']}): tiny policy, one {a.size}² observation pair a query, "
              f"{a.queries} queries")
        print("| path | median ms |\n|---|---|")
        print(f"| in process (CheckpointPolicy) | {res['in_process_ms_median']:.2f} |")
        print(f"| through cogvla serve on loopback | {res['remote_ms_median']:.2f} (p90 {res['remote_ms_p90']:.2f}) |")
        print(f"| of which the server's inference | {res['server_infer_ms_median']:.2f} |")
        print(f"| the protocol alone (a constant policy, served from a thread) | {res['protocol_only_ms_median']:.2f} |")
        print(f"overhead {res['overhead_ms_median']:.2f} ms; target <= {TARGET_MS} ms: {'met' if res['met'] else 'missed'}")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
