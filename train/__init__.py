"""Data (RLDS/TFDS), LoRA, optax, orbax checkpoints and the device mesh; ``convert``, the importer
of PyTorch checkpoints, which writes this package's checkpoint format; ``cli``, this package's
subcommands (data, train, export, convert, plot-train).
"""
