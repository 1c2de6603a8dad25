"""The bottom layer: what every package of the project may use, importing nothing of ours.

* ``atomic``: atomic file writes (reports, plots, JSON, videos);
* ``xla_flags``: the XLA flags set by default (applied by ``cogvla_jax`` and by ``cli``);
* ``compile_cache``: XLA's persistent compilation cache (``use_compile_cache``);
* ``provenance``: the device's name and the checkout's commit, as results record them;
* ``console``: what the subcommands share: ``UsageError``, ``--set`` and ``--tasks`` parsing,
  output-path checks, stdout kept pure while native code prints.

The layer order, bottom to top (tests/test_layers.py declares it and checks every import):
runtime; envs and cogvla_jax (the model), neither importing the other; configs; train; eval;
bench; cli (the ``cogvla`` entry point).
"""
