"""MJX LIBERO-style suites: scenes, tasks, predicates, controller, rendering, experts; ``cli``, the
``cogvla tasks`` and ``cogvla render`` subcommands.

Importing a submodule that does not exist fails loudly.
"""
