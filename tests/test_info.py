import json

import pytest

import cli
import configs
from cogvla_jax.flops import flops_per_sample
from cogvla_jax.info import ADDITIONS, report, xla_flops
from cogvla_jax.model import param_shapes


@pytest.fixture(scope="module")
def full():
    return report(configs.get("openvla-7b"))


def _block_params(w, mlp, layer_scale):
    # norm1, qkv, proj, norm2, fc1, fc2 (+ two LayerScales)
    return 2 * w + (3 * w * w + 3 * w) + (w * w + w) + 2 * w + (w * mlp + mlp) + (mlp * w + w) + (2 * w if layer_scale else 0)


def test_published_sizes(full):
    ref = full["params_reference"]
    # Llama-2-7B (LlamaForCausalLM, embeddings and lm_head included): 6.74B.
    assert abs(ref["llama_for_causal_lm"] / 6.74e9 - 1) < 0.005
    # DINOv2 ViT-L/14-reg4 (at 224 px): ~304M.
    assert abs(ref["vision_dino_timm"] / 304e6 - 1) < 0.01
    # The model holds the decoder without HF's untied lm_head (the L1 head replaces it)...
    assert full["params"]["llm"] == ref["llama_for_causal_lm"] - 32000 * 4096
    # ...and each tower without the blocks after its feature block and without the final norm.
    assert full["params"]["vision_dino"] == ref["vision_dino_timm"] - _block_params(1024, 4096, True) - 2 * 1024
    assert full["params"]["vision_siglip"] == ref["vision_siglip_timm"] - _block_params(1152, 4304, False) - 2 * 1152


def test_additions_are_reported_separately(full):
    adds = full["params_additions"]
    assert set(adds) == set(ADDITIONS)
    assert all(v > 0 for v in adds.values())
    # Encoder-FiLM: scale and shift, each Linear(4096 -> tower width), in every block that runs.
    assert adds["encoder_film"] == 23 * 2 * (4096 * 1024 + 1024) + 26 * 2 * (4096 * 1152 + 1152)
    # LFP routers: two 2-layer FiLM MLPs (hidden 2048) and a Linear(4096, 2), in the 24 pruning layers.
    assert adds["lfp_routers"] == 24 * (2 * (4096 * 2048 + 2048 + 2048 * 4096 + 4096) + 4096 * 2 + 2)
    assert full["params_total"] == sum(full["params"].values())


def test_openvla_7b_tokens_and_schedule(full):
    assert full["visual_tokens_llm"] == 128
    assert full["kept_per_layer"] == [128] * 8 + [108, 103, 97, 92, 86, 80, 73, 67, 60, 54, 47, 41, 35, 30, 24, 19] + [19] * 8


def test_dense_baseline_costs_at_least_2_5x(full):
    dense = report(configs.get("dense-openvla-7b"))
    assert dense["visual_tokens_llm"] == 512 and dense["pruning_layers"] == []
    assert dense["flops_per_sample"] >= 2.5 * full["flops_per_sample"]


def test_towers_stop_at_the_feature_block():
    shapes = param_shapes(configs.get("openvla-7b"))
    for tower, depth in (("dino", 24), ("siglip", 27)):
        blocks = sorted(int(k.split("_")[1]) for k in shapes[tower] if k.startswith("blocks_"))
        assert blocks == list(range(depth - 1)), tower
        assert "norm" not in shapes[tower]


@pytest.mark.parametrize("name", ["tiny", "tiny-dense", "tiny-fastv"])
def test_analytic_flops_match_xla_within_10_percent(name):
    cfg = configs.get(name)
    ratio = flops_per_sample(cfg) / xla_flops(cfg)
    assert 0.9 <= ratio <= 1.1, ratio


def test_cli_info_json(capsys):
    assert cli.main(["info", "--config", "openvla-7b", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("params_total", "flops_per_sample", "visual_tokens_llm", "kept_per_layer"):
        assert key in r
    assert r["visual_tokens_llm"] == 128 and r["flops_per_sample"] > 1e12


def test_cli_rejects_unknown_config_and_bad_override(capsys):
    assert cli.main(["info", "--config", "nope"]) == 2
    assert "unknown config name 'nope'" in capsys.readouterr().err
    assert cli.main(["info", "--config", "tiny", "--set", "lfp.etaa=1"]) == 2
    assert "lfp.etaa" in capsys.readouterr().err
    # NaN and inf crashed info; an eta that makes no layer prune kept use_lfp=true with no routers
    for bad, words in (("lfp.eta=nan", "finite float"), ("lfp.eta=inf", "finite float"), ("lfp.eta=2", "no layer prune"),
                       ("dino.mean=0.5,nan,0.5", "finite numbers")):
        assert cli.main(["info", "--config", "tiny", "--set", bad]) == 2, bad
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, (bad, err)
    assert cli.main(["info", "--config", "tiny", "--set", "lfp.eta=1.35"]) == 0    # the last layer still prunes
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:       # a --set without "=" is a usage error too: rc 2
        cli.main(["info", "--config", "tiny", "--set", "lfp.eta"])
    assert e.value.code == 2 and "--set expects key.path=value" in capsys.readouterr().err
