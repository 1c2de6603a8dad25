"""MJX LIBERO-style suites: scenes, tasks, predicates, controller, rendering, experts.

Not built yet (the envs issue). Importing a submodule that does not exist fails loudly.
"""
