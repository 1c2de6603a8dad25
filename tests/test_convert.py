"""cogvla convert: parity against the real PyTorch libraries (background, `pytest -m parity`), and the
key map, the report and every error path on synthetic OpenVLA-layout directories (no torch)."""

from __future__ import annotations

import json
import os
import pickle
import zipfile

import numpy as np
import pytest
from flax import traverse_util

import configs
from cogvla_jax.model import init_params, param_shapes
from train.convert import ConvertError, convert, keymap
from train.convert.source import SourceError, normalize
from train.convert.torchfile import TorchFileError, load as load_pt

TOL = 1e-4  # the bound on the relative error in fp32
SMALL = {"image_size": "28"}


# ----------------------------------------------------------------------------- parity (background)

@pytest.mark.parity
@pytest.mark.background
def test_parity_with_timm_transformers_peft(parity_report):
    r = parity_report
    assert "error" not in r, r.get("error")
    errs = r["errors"]
    expected = {f"{p}{t}_features{s}" for t in ("dino", "siglip") for p, s in
                (("", ""), ("oft_", "_merged"), ("oft_", "_lora_kept"), ("oft_", "_from_merged_file"), ("cogvla_", ""))}
    expected |= {"llm_hidden", "llm_logits", "oft_llm_hidden_merged", "oft_llm_logits_merged", "oft_llm_hidden_lora_kept",
                 "oft_llm_logits_lora_kept", "oft_llm_hidden_from_merged_file", "cogvla_llm_hidden", "projector",
                 "oft_projector", "oft_action_head", "oft_proprio_projector", "cogvla_action_head", "cogvla_proprio_projector"}
    assert expected <= set(errs), sorted(expected - set(errs))
    bad = {k: v for k, v in errs.items() if not v < TOL}
    assert not bad, f"relative errors above {TOL}: {bad}"


@pytest.mark.parity
@pytest.mark.background
def test_parity_lora_merged_equals_unmerged(parity_report):
    # the converter's merge of PEFT's adapter equals PEFT's own merge_and_unload, and kept LoRA
    # factors give the adapter's outputs (checked in test_parity_with_timm_transformers_peft)
    assert parity_report["merged_vs_premerged_max_abs"] < 1e-6
    reps = parity_report["reports"]
    assert reps["oft-base-keep"]["lora"]["mode"] == "kept" and reps["oft-base-merge"]["lora"]["mode"] == "merged"
    assert reps["oft-merged"]["lora"]["mode"] == "already merged in the model files"


@pytest.mark.parity
@pytest.mark.background
def test_parity_reports_are_complete(parity_report):
    reps = parity_report["reports"]
    for name, rep in reps.items():
        cfg = "tiny" if name in ("openvla-cogvla", "cogvla") else "tiny-dense"
        shapes = param_shapes(configs.get(cfg, {**SMALL, "llm.vocab_size": "320"}))
        assert rep["mapped"] + rep["new"] == len(traverse_util.flatten_dict(shapes)), name
        assert rep["unused"] > 0 and rep["derived"]["llm.vocab_size"] == 320
    assert reps["openvla-cogvla"]["new"] > 0 and reps["openvla-dense"]["new"] > 0   # heads, EFA, routers
    for name in ("oft-merged", "oft-base-merge", "oft-base-keep", "cogvla"):
        assert reps[name]["new"] == 0 and reps[name]["derived"]["action.readout_offset"] == -1
    assert reps["cogvla"]["derived"]["lfp.film_into_layer"] is False
    assert all(parity_report["forward_finite"].values()), parity_report["forward_finite"]


# ----------------------------------------------------------------------------- synthetic layouts (no torch)

@pytest.fixture(scope="module")
def dense():
    cfg = configs.get("tiny-dense", SMALL)
    import jax
    return cfg, traverse_util.flatten_dict(init_params(cfg, jax.random.PRNGKey(3)))


def _inverse(a, how):
    if how == "linear":
        return np.ascontiguousarray(a.T)
    if how == "conv":
        return np.ascontiguousarray(np.transpose(a, (3, 2, 0, 1)))
    if how == "agg":
        return a[None]
    return a


def _source_tensors(flat):
    """Our parameters (without the heads an OpenVLA model lacks) under OpenVLA's names and layouts."""
    out = {}
    for path, v in flat.items():
        if path[0] in ("action_head", "proprio_projector"):
            continue
        names, how = keymap.source_name(path)
        out[names[0]] = _inverse(np.asarray(v, np.float32), how)
    return out


def _write_openvla(d, flat, extra=None, drop=(), stats=True, heads=None):
    """Our parameters written back in OpenVLA's layout (through keymap's names), as two shards, with
    a config.json whose text_config gives the decoder's head count (``heads``: tiny-dense's; 0: none)."""
    from safetensors.numpy import save_file

    os.makedirs(d, exist_ok=True)
    heads = configs.get("tiny-dense", SMALL).llm.num_heads if heads is None else heads
    if heads:
        json.dump({"text_config": {"num_attention_heads": heads}}, open(os.path.join(d, "config.json"), "w"))
    tensors = {**_source_tensors(flat), **(extra or {})}
    gone = drop if callable(drop) else set(drop).__contains__
    tensors = {k: v for k, v in tensors.items() if not gone(k)}
    vision = {k: v for k, v in tensors.items() if k.startswith("vision_backbone.")}
    save_file(vision, os.path.join(d, "model-00001-of-00002.safetensors"))
    save_file({k: v for k, v in tensors.items() if k not in vision}, os.path.join(d, "model-00002-of-00002.safetensors"))
    if stats:
        entry = {"mean": [0.0] * 7, "std": [1.0] * 7, "min": [-2.0] * 7, "max": [2.0] * 7, "q01": [-1.0] * 7,
                 "q99": [1.0] * 7, "mask": [True] * 6 + [False]}
        pro = {k: (v + v[:1]) if isinstance(v, list) else v for k, v in entry.items()}
        pro["mask"] = [True] * 8
        json.dump({"libero_spatial_no_noops": {"action": entry, "proprio": pro, "num_transitions": 10,
                                               "num_trajectories": 2}}, open(os.path.join(d, "dataset_statistics.json"), "w"))
    return d


def test_round_trip_through_openvla_layout(dense, tmp_path):
    cfg, flat = dense
    src = _write_openvla(str(tmp_path / "src"), flat)
    rep = convert("openvla", src, str(tmp_path / "out"), config="tiny-dense", overrides=SMALL)
    from train import checkpoint as ckpt_lib
    ld = ckpt_lib.load(rep.out)
    got = traverse_util.flatten_dict(ld.params)
    for path, v in flat.items():
        if path[0] in ("action_head", "proprio_projector"):
            continue
        np.testing.assert_array_equal(np.asarray(got[path]), np.asarray(v), err_msg="/".join(path))
    assert {t.split("/")[0] for t, _ in rep.new} == {"action_head", "proprio_projector"}
    assert rep.unused == [] and len(rep.mapped) + len(rep.new) == len(flat)
    assert ld.statistics and os.path.exists(os.path.join(rep.out, "conversion.json"))
    text = rep.text()
    assert "newly initialized: " in text and "dino/blocks_{0..1}/attn/qkv/kernel" in text


def test_openvla_without_statistics_converts_but_does_not_evaluate(dense, tmp_path):
    cfg, flat = dense
    src = _write_openvla(str(tmp_path / "src"), flat, stats=False)
    rep = convert("openvla", src, str(tmp_path / "out"), config="tiny-dense", overrides=SMALL)
    assert any("no statistics" in n for n in rep.notes)
    from eval.policy import CheckpointPolicy, PolicyError
    from train import checkpoint as ckpt_lib
    ld = ckpt_lib.load(rep.out)
    assert ld.statistics == {}
    with pytest.raises(PolicyError, match="no dataset statistics"):
        CheckpointPolicy(ld)


def test_errors(dense, tmp_path):
    cfg, flat = dense
    with pytest.raises(SourceError, match="no such directory"):
        convert("openvla", str(tmp_path / "nope"), str(tmp_path / "o0"), config="tiny-dense")
    with pytest.raises(ConvertError, match="--from must be one of"):
        convert("octo", str(tmp_path), str(tmp_path / "o0"))
    # an unknown tensor is an error, not silently dropped
    src = _write_openvla(str(tmp_path / "extra"), flat, extra={"vision_backbone.featurizer.mystery": np.zeros(3, np.float32)})
    with pytest.raises(ConvertError, match="(?s)fit no parameter.*mystery"):
        convert("openvla", src, str(tmp_path / "o1"), config="tiny-dense", overrides=SMALL)
    # the wrong config: shapes named with both sides
    src = _write_openvla(str(tmp_path / "ok"), flat)
    with pytest.raises(ConvertError, match=r"disagrees with the source's sizes: llm\.mlp_dim=96 \(the source: 128"):
        convert("openvla", src, str(tmp_path / "o2"), config="tiny-dense", overrides={**SMALL, "llm.mlp_dim": "96"})
    # what the sizes read from the source do not cover (the image size: the position embeddings)
    with pytest.raises(ConvertError, match=r"(?s)shape mismatch.*dino/pos_embed"):
        convert("openvla", src, str(tmp_path / "o2"), config="tiny-dense", overrides={"image_size": "42"})
    # an OFT run lacking its action head: fine-tuned parameters must not be silently re-initialized
    oft = _write_openvla(str(tmp_path / "oft"), flat)
    os.makedirs(os.path.join(oft, "lora_adapter"))
    json.dump({"r": 4, "lora_alpha": 8}, open(os.path.join(oft, "lora_adapter", "adapter_config.json"), "w"))
    with pytest.raises(ConvertError, match="(?s)have no source tensor.*action_head"):
        convert("openvla-oft", oft, str(tmp_path / "o3"), config="tiny-dense", overrides=SMALL)
    # an adapter under --from openvla
    with pytest.raises(SourceError, match="use --from openvla-oft or --from cogvla"):
        convert("openvla", oft, str(tmp_path / "o4"), config="tiny-dense", overrides=SMALL)
    # --keep-lora on weights that already have the adapter merged in
    with pytest.raises(ConvertError, match="already have lora_adapter/ merged"):
        convert("openvla-oft", oft, str(tmp_path / "o5"), config="tiny-dense", overrides=SMALL, keep_lora=True)
    # unsupported adapter forms
    json.dump({"r": 4, "lora_alpha": 8, "use_dora": True}, open(os.path.join(oft, "lora_adapter", "adapter_config.json"), "w"))
    with pytest.raises(SourceError, match="use_dora"):
        convert("openvla-oft", oft, str(tmp_path / "o6"), config="tiny-dense", overrides=SMALL)
    # a run saved without merged weights needs --base
    run = tmp_path / "run"
    os.makedirs(run / "lora_adapter")
    json.dump({"r": 4, "lora_alpha": 8}, open(run / "lora_adapter" / "adapter_config.json", "w"))
    with pytest.raises(SourceError, match="pass --base DIR"):
        convert("openvla-oft", str(run), str(tmp_path / "o7"), config="tiny-dense")
    # an existing output is kept
    os.makedirs(tmp_path / "exists")
    with pytest.raises(ConvertError, match="--overwrite"):
        convert("openvla", src, str(tmp_path / "exists"), config="tiny-dense", overrides=SMALL)
    # a config.json that disagrees with the target config's other fields
    json.dump({"text_config": {"num_attention_heads": cfg.llm.num_heads, "rope_theta": 5.0}}, open(os.path.join(src, "config.json"), "w"))
    with pytest.raises(ConvertError, match="rope_theta 5.0"):
        convert("openvla", src, str(tmp_path / "o8"), config="tiny-dense", overrides=SMALL)


def test_sizes_come_from_the_source_and_a_mismatch_is_refused(dense, tmp_path):
    """Issue 26: the converter read no sizes and accepted a tower one block short, a wrong head count
    without config.json and a source without towers. Now the sizes come from the source, --set may
    only agree with them, and the rest is refused."""
    cfg, flat = dense
    ok = _write_openvla(str(tmp_path / "ok"), flat)
    # sizes from the source: a config of other sizes converts to the source's, each reported
    rep = convert("openvla", ok, str(tmp_path / "o1"), config="tiny-dense", overrides=SMALL)
    assert rep.derived == []          # tiny-dense is the source's shape: nothing to derive
    import jax
    wide_cfg = configs.get("tiny-dense", {**SMALL, "llm.mlp_dim": "96", "dino.mlp_dim": "80", "llm.depth": "3"})
    wide = _write_openvla(str(tmp_path / "wide"), traverse_util.flatten_dict(init_params(wide_cfg, jax.random.PRNGKey(1))))
    rep = convert("openvla", wide, str(tmp_path / "o1w"), config="tiny-dense", overrides=SMALL)
    assert {(f, v) for f, v, _ in rep.derived} == {("llm.mlp_dim", 96), ("dino.mlp_dim", 80), ("llm.depth", 3)}
    heads = 2 if cfg.llm.num_heads != 2 else 4
    other = _write_openvla(str(tmp_path / "other"), flat, heads=heads)
    rep = convert("openvla", other, str(tmp_path / "o2"), config="tiny-dense", overrides=SMALL)
    assert ("llm.num_heads", heads) in [(f, v) for f, v, _ in rep.derived]
    from train import checkpoint as ckpt_lib
    assert ckpt_lib.load(rep.out).config.llm.num_heads == heads
    # an explicit --set must agree with the source
    with pytest.raises(ConvertError, match=rf"llm\.num_heads={cfg.llm.num_heads} \(the source: {heads}"):
        convert("openvla", other, str(tmp_path / "o3"), config="tiny-dense",
                overrides={**SMALL, "llm.num_heads": str(cfg.llm.num_heads)})
    # no config.json: the head count is not in any tensor's shape, so it must be given
    bare = _write_openvla(str(tmp_path / "bare"), flat, heads=0)
    with pytest.raises(ConvertError, match=r"head count cannot be read from tensor shapes.*--set llm\.num_heads=N"):
        convert("openvla", bare, str(tmp_path / "o4"), config="tiny-dense", overrides=SMALL)
    rep = convert("openvla", bare, str(tmp_path / "o5"), config="tiny-dense",
                  overrides={**SMALL, "llm.num_heads": str(cfg.llm.num_heads)})
    assert any("head count is --set's" in n for n in rep.notes)
    # a whole timm tower (every block and the final norm): its depth is read, one block short is refused
    w = cfg.dino.width
    last = {k.replace(f"blocks.{cfg.dino.blocks_used - 1}.", f"blocks.{cfg.dino.depth - 1}."): v
            for k, v in _source_tensors(flat).items() if k.startswith(f"vision_backbone.featurizer.blocks.{cfg.dino.blocks_used - 1}.")}
    full = _write_openvla(str(tmp_path / "full"), flat, extra={**last, "vision_backbone.featurizer.norm.weight": np.ones(w, np.float32),
                                                              "vision_backbone.featurizer.norm.bias": np.zeros(w, np.float32)})
    rep = convert("openvla", full, str(tmp_path / "o6"), config="tiny-dense", overrides=SMALL)
    assert not rep.derived and any("after the feature block" in why for _, why in rep.unused)
    with pytest.raises(ConvertError, match=rf"dino\.depth={cfg.dino.depth - 1} \(the source: {cfg.dino.depth}"):
        convert("openvla", full, str(tmp_path / "o7"), config="tiny-dense",
                overrides={**SMALL, "dino.depth": str(cfg.dino.depth - 1)})
    # only the language model: the towers and the projector are not the target's additions
    lm_only = _write_openvla(str(tmp_path / "lm"), flat, drop=lambda k: k.startswith("vision_backbone.") or k.startswith("projector."))
    with pytest.raises(ConvertError, match=r"(?s)have no source tensor, though an openvla checkpoint holds them.*dino/"):
        convert("openvla", lm_only, str(tmp_path / "o9"), config="tiny-dense", overrides=SMALL)
    rep = convert("openvla", lm_only, str(tmp_path / "o10"), config="tiny-dense", overrides=SMALL, allow_new=True)
    assert any(t.startswith("dino/") for t, _ in rep.new)
    assert not os.path.exists(tmp_path / "o9") and not os.path.exists(tmp_path / "o7")



def test_damaged_safetensors_are_one_line_errors(dense, tmp_path, capsys):
    """A corrupt model.safetensors crashed `cogvla convert` with SafetensorError (issue 26): a
    damaged header, an emptied file and a body cut short are each one line and rc 2."""
    import cli
    cfg, flat = dense
    sets = sum((["--set", f"{k}={v}"] for k, v in SMALL.items()), [])
    for name, damage in (("header", lambda b: b"\xff" * 64), ("empty", lambda b: b""), ("cut", lambda b: b[: len(b) // 2])):
        src = _write_openvla(str(tmp_path / name), flat)
        shard = os.path.join(src, "model-00002-of-00002.safetensors")
        data = open(shard, "rb").read()
        open(shard, "wb").write(damage(data))
        out = tmp_path / f"out-{name}"
        assert cli.main(["convert", "--from", "openvla", "--src", src, "--out", str(out), "--config", "tiny-dense",
                         *sets]) == 2, name
        err = capsys.readouterr().err
        assert "model-00002-of-00002.safetensors" in err and "Traceback" not in err, (name, err)
        assert len(err.strip().splitlines()) == 1 and not out.exists(), (name, err)


def test_normalized_names():
    assert normalize("module.model.fc1.weight") == "model.fc1.weight"
    assert normalize("base_model.model.vision_backbone.vision_backbone.featurizer.blocks.3.block.attn.qkv.weight") == \
        "vision_backbone.featurizer.blocks.3.attn.qkv.weight"
    assert normalize("vision_backbone.featurizer.blocks.0.block.mlp.fc1.base_layer.bias") == \
        "vision_backbone.featurizer.blocks.0.mlp.fc1.bias"
    assert normalize("vision_backbone.fused_featurizer.blocks.2.scale.weight") == \
        "vision_backbone.fused_featurizer.blocks.2.film.scale.weight"
    assert normalize("vision_aggr_fused_featurizer") == "vision_backbone.fused_featurizer.agg_tokens"
    assert keymap.source_name(("llm", "layers_9", "router", "film_beta", "fc2", "kernel")) == \
        (("language_model.model.layers.9.router.shift.2.weight",), "linear")
    assert keymap.source_name(("gate", "fc1", "bias")) == (("aggregation_router.router.0.bias",), "copy")


def test_torchfile_rejects_what_is_not_a_state_dict(tmp_path):
    p = tmp_path / "legacy.pt"
    p.write_bytes(b"\x80\x02not a zip")
    with pytest.raises(TorchFileError, match="legacy"):
        load_pt(str(p))
    z = tmp_path / "nopkl.pt"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("archive/version", "3")
    with pytest.raises(TorchFileError, match="data.pkl"):
        load_pt(str(z))
    z = tmp_path / "evil.pt"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("archive/data.pkl", pickle.dumps({"x": os.system}, protocol=2))
    with pytest.raises(TorchFileError, match="system"):
        load_pt(str(z))


def test_init_only_gives_the_full_initialization_values():
    # the converter initializes what a pretrained checkpoint lacks without a second full model in memory
    import jax
    cfg = configs.get("tiny", SMALL)
    full = traverse_util.flatten_dict(init_params(cfg, jax.random.PRNGKey(0), blockwise=True))
    want = {p for p in full if p[0] in ("action_head", "gate") or "router" in p or "film" in p or p[-1] == "agg_tokens"}
    part = init_params(cfg, jax.random.PRNGKey(0), only=want.__contains__)
    assert set(part) == want
    for p in want:
        np.testing.assert_array_equal(np.asarray(part[p]), np.asarray(full[p]), err_msg="/".join(p))


def test_training_from_a_converted_checkpoint_names_differing_config_fields(dense, tmp_path):
    from train import config as train_config
    from train.checkpoint import CheckpointError
    from train.selfcheck import synthetic_episodes
    from train.trainer import train

    cfg, flat = dense
    src = _write_openvla(str(tmp_path / "src"), flat)
    rep = convert("openvla", src, str(tmp_path / "ckpt"), config="tiny-dense", overrides=SMALL)
    run = train_config.get("tiny-dense", {**SMALL, "llm.mlp_dim": "96", "train.init": rep.out, "train.steps": "1",
                                          "train.batch_size": "2", "train.tensorboard": "false"})
    with pytest.raises(CheckpointError, match=r"(?s)do not fit.*its config differs in llm\.mlp_dim: 128 -> 96"):
        train(run, [(synthetic_episodes("synthetic_libero", 2, 12, 28), 1.0)], str(tmp_path / "run"), progress=False,
              log=lambda m: None)
