"""Every LIBERO task's goal compiled from a live env (envs/libero/goals.py), as a check that the port
covers them all: ``python -m envs.libero.check_goals [--suites spatial object] [--out specs.json]``.
Exits 1 if any task uses a predicate or object kind that is not ported. All 40 compile (65 s on the
2-core CPU). A module of its own because it builds envs with envs/libero/scene.py, which imports goals.
"""

from __future__ import annotations

import json
import sys

from envs.libero.goals import GoalSpec, compile_goals


def _main(argv=None) -> int:
    """Compile the goal spec of every task of the four suites from live envs; print them and the time."""
    import argparse
    import time

    from envs.libero import real as lib
    from envs.libero import scene

    p = argparse.ArgumentParser(prog="python -m envs.libero.check_goals", description=_main.__doc__)
    p.add_argument("--suites", nargs="*", default=list(lib.LIBERO_SUITES))
    p.add_argument("--out", help="write {suite/task: spec JSON} here")
    args = p.parse_args(argv)
    specs, t0, failed = {}, time.perf_counter(), []
    for suite in args.suites:
        with lib.quiet_stdout():
            from libero.libero import benchmark

            n = benchmark.get_benchmark_dict()[lib.LIBERO_SUITES[lib.suite_name(suite)]]().n_tasks
        for task in range(n):
            t = time.perf_counter()
            env = scene.build_env(suite, task)
            try:
                env.reset()
                spec = compile_goals(env)
                assert GoalSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec
                specs[f"{suite}/{task}"] = spec.to_json()
                kinds = ", ".join(f"{a.kind}{a.args}" for a in spec.atoms)
                print(f"{suite} {task}: {kinds}  ({time.perf_counter() - t:.1f} s)", flush=True)
            except NotImplementedError as e:
                failed.append((suite, task, str(e)))
                print(f"{suite} {task}: NOT PORTED: {e}", flush=True)
            finally:
                env.close()
    print(f"{len(specs)} specs compiled, {len(failed)} not ported, in {time.perf_counter() - t0:.1f} s")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(specs, f, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(_main())
