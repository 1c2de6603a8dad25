"""The L1 regression action head and the proprio projector (OpenVLA-OFT's shapes and names)."""

from __future__ import annotations

import flax.linen as nn
import jax

from .common import GeluMLP, dense


class MLPResNetBlock(nn.Module):
    dim: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        h = nn.LayerNorm(1e-5, dtype=self.dtype, param_dtype=self.param_dtype, name="ffn_0")(x)
        h = jax.nn.relu(dense(self.dim, "ffn_1", self.dtype, self.param_dtype)(h))
        return x + h


class ActionHead(nn.Module):
    """hidden (B, K, D * W) -> actions (B, K, D): LayerNorm, Linear, ReLU, residual blocks,
    LayerNorm, Linear."""

    hidden: int
    action_dim: int
    num_blocks: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        ln = lambda name: nn.LayerNorm(1e-5, dtype=self.dtype, param_dtype=self.param_dtype, name=name)
        x = jax.nn.relu(dense(self.hidden, "fc1", self.dtype, self.param_dtype)(ln("layer_norm1")(x)))
        for i in range(self.num_blocks):
            x = MLPResNetBlock(self.hidden, self.dtype, self.param_dtype, name=f"mlp_resnet_blocks_{i}")(x)
        return dense(self.action_dim, "fc2", self.dtype, self.param_dtype)(ln("layer_norm2")(x))


class ProprioProjector(GeluMLP):
    """Normalized proprio (B, P) -> one LLM token (B, 1, W): Linear, GELU, Linear (hidden = out = W)."""

    def __call__(self, proprio):
        return super().__call__(proprio.astype(self.dtype))[:, None, :]
