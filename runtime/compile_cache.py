"""XLA's persistent compilation cache, shared by every command that compiles (train, eval, serve,
demo, grid, the evaluation shards, bench model)."""

from __future__ import annotations

import os


def use_compile_cache(path: str | None = None) -> None:
    """XLA's persistent compilation cache (a 7B train step compiles for minutes) for every later
    compile in this process, keyed by the program, its compile options and the XLA flags: at
    ``path`` (created) if given, else JAX's own JAX_COMPILATION_CACHE_DIR if set, else
    ~/.cache/cogvla/xla. A cache JAX already set up (or found disabled) in this process is set up
    again, so a directory given after an earlier compile takes effect."""
    import jax
    from jax._src import compilation_cache

    if path is None and os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    path = os.path.abspath(path) if path is not None else os.path.expanduser("~/.cache/cogvla/xla")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    compilation_cache.reset_cache()
