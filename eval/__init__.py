"""Batched closed-loop evaluation, reports and ablation grids (docs/eval.md).

* ``policy``: the Policy interface, and checkpoint, function, expert and random policies;
* ``rollout``: the lockstep episode loop over one compiled chunk program;
* ``evaluate``: ``cogvla eval`` (EvalConfig, preflight, evaluate);
* ``report``: results.json, results.md (Table 1's layout), the bar chart, GIFs;
* ``grid``: ``cogvla grid``; ``demo``: ``cogvla demo`` (make demo and the GPU reference run);
* ``serve``: ``cogvla serve``; ``remote``: its client, ``RemotePolicy`` (``cogvla eval --server``);
* ``selfcheck``: the closed-loop checks the tests run in the background;
* ``cli``: this package's subcommands (experts, ladder, demos, eval, trace, serve, demo, grid).
"""
