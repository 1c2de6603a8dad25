"""Data (RLDS/TFDS), LoRA, optax, orbax checkpoints and the device mesh.

Not built yet (the data and training issues).
"""
