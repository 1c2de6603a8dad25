import pytest

import configs
from cogvla_jax.config import ConfigError, override


def test_every_named_config_builds():
    for name in configs.names():
        cfg = configs.get(name)
        assert cfg.name == name
        assert cfg.num_visual_tokens > 0


def test_overrides_coerce_and_validate():
    cfg = configs.get("tiny", {"lfp.eta": "0.3", "num_images": "3", "efa.use_gate": "false", "action.head_hidden": "32"})
    assert (cfg.lfp.eta, cfg.num_images, cfg.efa.use_gate, cfg.action.head_hidden) == (0.3, 3, False, 32)
    with pytest.raises(ConfigError, match="unknown config field 'lfp.etaa'"):
        override(cfg, {"lfp.etaa": 1})
    with pytest.raises(ConfigError, match="'num_images' must be an int"):
        override(cfg, {"num_images": "two"})
    with pytest.raises(ConfigError, match="config field 'attention' must be one of"):
        override(cfg, {"attention": "sparse"})
    with pytest.raises(ConfigError, match="'efa' is a section"):
        override(cfg, {"efa": "x"})


def test_invalid_configs_name_the_field():
    with pytest.raises(ConfigError, match="'image_size' must be a multiple of dino.patch_size=14"):
        configs.get("tiny", {"image_size": "50"})
    with pytest.raises(ConfigError, match="dense_baseline.*lfp.use_lfp"):
        configs.get("tiny", {"dense_baseline": "true"})
    with pytest.raises(ConfigError, match="llm.num_heads"):
        configs.get("tiny", {"llm.num_heads": "3"})


def test_dense_variant_and_aliases():
    d = configs.get("dense-openvla-7b")
    assert d.dense_baseline and d.attention == "bidirectional" and not d.lfp.use_lfp
    assert d.tokens_per_image == 256 and d.num_visual_tokens == 512
    assert configs.get("cogvla-7b").llm == configs.get("openvla-7b").llm
    a = configs.get("openvla-7b-aloha")
    assert (a.action.chunk, a.action.dim, a.num_images) == (25, 14, 3)


def test_overrides_are_applied_together_then_checked():
    """Issue 26: `--set dino.width=64 --set dino.num_heads=4` was refused because each override
    was checked on its own (width 64 against the old head count); now a section is checked once
    with all its edits, in either order, and a bad combination is still refused."""
    base = configs.get("tiny")
    assert base.dino.width % 5 and 50 % base.dino.num_heads      # one at a time, both orders failed
    for updates in ({"dino.width": "50", "dino.num_heads": "5"}, {"dino.num_heads": "5", "dino.width": "50"}):
        cfg = configs.get("tiny", updates)
        assert (cfg.dino.width, cfg.dino.num_heads) == (50, 5)
    with pytest.raises(ConfigError, match="dino.num_heads' must be a divisor of width=50"):
        configs.get("tiny", {"dino.width": "50", "dino.num_heads": "7"})
    with pytest.raises(ConfigError, match="both set it"):
        override(base, {"dino": "x", "dino.width": "50"})
    from train import config as train_config
    with pytest.raises(ConfigError, match="unknown config field 'train.nope'"):
        train_config.get("tiny", {"train.nope": "1"})
    assert train_config.get("tiny", {"train.optim.lr": "1e-3", "train.steps": "7"}).train.steps == 7
