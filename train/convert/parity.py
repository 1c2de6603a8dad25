"""The converter's parity check against the real PyTorch libraries (tests/test_convert.py reads it).

    python -m train.convert.parity --out parity.json [--keep DIR]

1. A Python 3.11 reference environment (``.venv-parity``, pinned in tests/parity/requirements.txt:
   torch, timm, transformers, peft, safetensors) is created once and reused while the pins hold.
2. ``tests/parity/make_reference.py`` runs in it: tiny random timm DINOv2-reg4 and SigLIP towers, a
   tiny HF LlamaForCausalLM, OFT's heads, a PEFT adapter, all saved in OpenVLA's, OFT's and
   CogVLA's layouts, with reference outputs (towers at the feature block, Llama hidden states and
   logits, heads, with and without LoRA).
3. Here, in the project's environment: every layout is converted with ``train.convert`` and
   our modules are run on the same inputs. The JSON holds each relative error
   (max |ours - theirs| / max |theirs|), the conversion counts and the converted checkpoints' paths.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from runtime.atomic import write_json

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REQUIREMENTS = os.path.join(ROOT, "tests", "parity", "requirements.txt")
SCRIPT = os.path.join(ROOT, "tests", "parity", "make_reference.py")
IMAGE = 28          # the eval selfcheck's render size, so its compiled chunk program serves the converted checkpoint
VOCAB_ROWS = 320    # padded past the byte tokenizer's 259 rows, as OpenVLA pads 32000 to 32064
OVERRIDES = {"image_size": str(IMAGE)}


def reference_env(venv: str | None = None, log=print) -> str:
    """The reference interpreter: created (python3.11 -m venv, pip install -r requirements) unless a
    venv with the same requirements exists."""
    venv = venv or os.environ.get("COGVLA_PARITY_VENV") or os.path.join(ROOT, ".venv-parity")
    py = os.path.join(venv, "bin", "python")
    stamp = os.path.join(venv, ".requirements-" + hashlib.sha1(open(REQUIREMENTS, "rb").read()).hexdigest()[:12])
    if os.path.exists(stamp) and os.path.exists(py):
        return py
    base = shutil.which("python3.11")
    if base is None:
        raise RuntimeError("the parity check needs python3.11 (torch's local CPU-machine wheels are for 3.11); "
                           "set COGVLA_PARITY_VENV to a venv with tests/parity/requirements.txt installed")
    t0 = time.perf_counter()
    shutil.rmtree(venv, ignore_errors=True)
    subprocess.run([base, "-m", "venv", venv], check=True)
    subprocess.run([py, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r", REQUIREMENTS],
                   check=True, stdout=subprocess.DEVNULL)
    open(stamp, "w").close()
    log(f"parity: reference environment built in {time.perf_counter() - t0:.0f} s at {venv}")
    return py


def spec(cfg) -> dict:
    from cogvla_jax.lfp import schedule_for

    return {"seed": 0, "batch": 2, "image_size": cfg.image_size, "patch": cfg.dino.patch_size,
            "dino": {"width": cfg.dino.width, "depth": cfg.dino.depth, "heads": cfg.dino.num_heads, "mlp": cfg.dino.mlp_dim,
                     "reg_tokens": cfg.dino.num_reg_tokens},
            "siglip": {"width": cfg.siglip.width, "depth": cfg.siglip.depth, "heads": cfg.siglip.num_heads,
                       "mlp": cfg.siglip.mlp_dim},
            "llm": {"width": cfg.llm.width, "depth": cfg.llm.depth, "heads": cfg.llm.num_heads, "mlp": cfg.llm.mlp_dim,
                    "vocab_rows": VOCAB_ROWS, "rms_eps": cfg.llm.rms_eps, "rope_theta": cfg.llm.rope_theta, "seq": 12},
            "action": {"chunk": cfg.action.chunk, "dim": cfg.action.dim, "head_hidden": cfg.action.head_hidden or cfg.llm.width,
                       "head_blocks": cfg.action.head_blocks, "proprio_dim": cfg.action.proprio_dim},
            "efa": {"agg_tokens": cfg.efa.num_agg_tokens, "gate_hidden": cfg.efa.gate_hidden},
            "lfp": {"film_hidden": cfg.lfp.film_hidden, "router_layers": [i for i, k in enumerate(schedule_for(cfg)) if k is not None]},
            "lora": {"r": 4, "alpha": 8}, "dataset": "libero_spatial_no_noops"}


def rel_err(ours, theirs) -> float:
    ours, theirs = np.asarray(ours, np.float64), np.asarray(theirs, np.float64)
    if ours.shape != theirs.shape:
        raise AssertionError(f"shape {ours.shape} vs the reference's {theirs.shape}")
    return float(np.max(np.abs(ours - theirs)) / max(np.max(np.abs(theirs)), 1e-30))


# ----------------------------------------------------------------------------- our side

def _tower(cfg, which, params, pixels, lora=None):
    from cogvla_jax.vision import VisionTower

    tc = cfg.dino if which == "dino" else cfg.siglip
    m = VisionTower(tc, num_agg=0, film=False, dtype="float32", param_dtype="float32")
    keep = {k: v for k, v in params[which].items() if k not in ("agg_tokens",)}
    keep = {k: ({kk: vv for kk, vv in v.items() if kk != "film"} if k.startswith("blocks_") else v) for k, v in keep.items()}
    variables = {"params": keep}
    if lora is not None and which in lora[0]:
        from train.lora import scaled
        variables["lora"] = scaled(lora[0][which], lora[1])
    return np.asarray(m.apply(variables, pixels))


def _llm(cfg, params, input_ids, lm_head, lora=None):
    import jax.numpy as jnp

    from cogvla_jax.catten import SeqLayout
    from cogvla_jax.llama import Llama

    s = input_ids.shape[1]
    layout = SeqLayout(num_visual=1, num_proprio=0, num_prompt=s - 4, num_action=1)   # length s, all causal below
    assert layout.length == s
    m = Llama(cfg.llm, cfg.lfp, (None,) * cfg.llm.depth, "causal", layout, "float32", "float32", with_lm_head=True)
    p = {k: ({kk: vv for kk, vv in v.items() if kk != "router"} if k.startswith("layers_") else v)
         for k, v in params["llm"].items()}
    p["lm_head"] = {"kernel": jnp.asarray(lm_head.T)}
    variables = {"params": p}
    if lora is not None:
        from train.lora import scaled
        variables["lora"] = scaled(lora[0]["llm"], lora[1])
    x = m.apply(variables, jnp.asarray(input_ids), method=Llama.embed)
    valid = jnp.ones(input_ids.shape, bool)
    h, logits = m.apply(variables, x, valid, jnp.ones((input_ids.shape[0], s - 4), bool))
    return np.asarray(h), np.asarray(logits)


def _module(cls, params, x, *args):
    return np.asarray(cls(*args, "float32", "float32").apply({"params": params}, x))


def run(out_json: str, keep: str | None = None, log=print) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_default_matmul_precision", "highest")
    import configs
    from train.convert import convert
    from cogvla_jax.efa import FusedProjector
    from cogvla_jax.heads import ActionHead, ProprioProjector
    from train import checkpoint as ckpt_lib

    t0 = time.perf_counter()
    res: dict = {"errors": {}, "timing": {}}
    py = reference_env(log=log)
    res["timing"]["env_s"] = round(time.perf_counter() - t0, 1)
    work = keep or tempfile.mkdtemp(prefix="cogvla-parity-")
    os.makedirs(work, exist_ok=True)
    fx = os.path.join(work, "fixtures")
    cfg_dense = configs.get("tiny-dense", OVERRIDES)
    with open(os.path.join(work, "spec.json"), "w") as f:
        json.dump(spec(configs.get("tiny", OVERRIDES)), f)
    t1 = time.perf_counter()
    subprocess.run([py, SCRIPT, "--spec", os.path.join(work, "spec.json"), "--out", fx], check=True,
                   stdout=subprocess.DEVNULL)
    res["timing"]["reference_s"] = round(time.perf_counter() - t1, 1)
    res["manifest"] = json.load(open(os.path.join(fx, "manifest.json"))).get("versions")
    ref = dict(np.load(os.path.join(fx, "reference.npz")))
    # the language head, which the converter leaves out, read for the logits comparison alone
    from train.convert.source import read_safetensors, safetensors_files
    base_dir = os.path.join(fx, "openvla")
    base_tensors = {}
    for f in safetensors_files(base_dir):
        base_tensors.update(read_safetensors(f, base_dir))
    lm_head = base_tensors["language_model.lm_head.weight"].load()

    t2 = time.perf_counter()
    ck = os.path.join(work, "converted")
    runs = {  # name: (kind, src, base, config, keep_lora)
        "openvla-dense": ("openvla", "openvla", None, "tiny-dense", False),
        "openvla-cogvla": ("openvla", "openvla", None, "tiny", False),
        "oft-merged": ("openvla-oft", "oft_merged", None, "tiny-dense", False),
        "oft-base-merge": ("openvla-oft", "oft_run", "openvla", "tiny-dense", False),
        "oft-base-keep": ("openvla-oft", "oft_run", "openvla", "tiny-dense", True),
        "cogvla": ("cogvla", "cogvla_run", "openvla", "tiny", False),
    }
    res["reports"], loaded = {}, {}
    for name, (kind, src, base, cname, keep_lora) in runs.items():
        rep = convert(kind, os.path.join(fx, src), os.path.join(ck, name), config=cname, overrides=OVERRIDES,
                      base=os.path.join(fx, base) if base else None, keep_lora=keep_lora, overwrite=True)
        res["reports"][name] = {"mapped": len(rep.mapped), "new": len(rep.new), "unused": len(rep.unused),
                                "derived": {f: v for f, v, _ in rep.derived}, "lora": rep.lora, "path": rep.out,
                                "text_lines": len(rep.text().splitlines())}
        loaded[name] = ckpt_lib.load(rep.out, merge_lora=not keep_lora)
    res["timing"]["convert_s"] = round(time.perf_counter() - t2, 1)

    e = res["errors"]
    pix = jnp.asarray(ref["pixels"])
    for which in ("dino", "siglip"):
        e[f"{which}_features"] = rel_err(_tower(cfg_dense, which, loaded["openvla-dense"].params, pix), ref[f"{which}_features"])
        e[f"oft_{which}_features_merged"] = rel_err(_tower(cfg_dense, which, loaded["oft-base-merge"].params, pix), ref[f"oft_{which}_features"])
        kl = loaded["oft-base-keep"]
        e[f"oft_{which}_features_lora_kept"] = rel_err(_tower(cfg_dense, which, kl.params, pix, (kl.lora, kl.lora_scale)),
                                                       ref[f"oft_{which}_features"])
        e[f"oft_{which}_features_from_merged_file"] = rel_err(_tower(cfg_dense, which, loaded["oft-merged"].params, pix),
                                                              ref[f"oft_{which}_features"])
        e[f"cogvla_{which}_features"] = rel_err(_tower(configs.get("tiny", OVERRIDES), which, loaded["cogvla"].params, pix),
                                                ref[f"cogvla_{which}_features_nofilm"])
    ids = ref["input_ids"]
    h, logits = _llm(loaded["openvla-dense"].config, loaded["openvla-dense"].params, ids, lm_head)
    e["llm_hidden"], e["llm_logits"] = rel_err(h, ref["llm_hidden"]), rel_err(logits, ref["llm_logits"])
    h, logits = _llm(loaded["oft-base-merge"].config, loaded["oft-base-merge"].params, ids, lm_head)
    e["oft_llm_hidden_merged"], e["oft_llm_logits_merged"] = rel_err(h, ref["oft_llm_hidden"]), rel_err(logits, ref["oft_llm_logits"])
    kl = loaded["oft-base-keep"]
    h, logits = _llm(kl.config, kl.params, ids, lm_head, (kl.lora, kl.lora_scale))
    e["oft_llm_hidden_lora_kept"], e["oft_llm_logits_lora_kept"] = rel_err(h, ref["oft_llm_hidden"]), rel_err(logits, ref["oft_llm_logits"])
    h, _ = _llm(loaded["oft-merged"].config, loaded["oft-merged"].params, ids, lm_head)
    e["oft_llm_hidden_from_merged_file"] = rel_err(h, ref["oft_llm_hidden"])
    h, _ = _llm(loaded["cogvla"].config, loaded["cogvla"].params, ids, lm_head)
    e["cogvla_llm_hidden"] = rel_err(h, ref["cogvla_llm_hidden"])

    w = cfg_dense.llm.width
    vis = cfg_dense.dino.width + cfg_dense.siglip.width
    e["projector"] = rel_err(_module(FusedProjector, loaded["openvla-dense"].params["projector"], ref["projector_input"], vis, w),
                             ref["projector_output"])
    e["oft_projector"] = rel_err(_module(FusedProjector, loaded["oft-base-merge"].params["projector"], ref["projector_input"], vis, w),
                                 ref["oft_projector_output"])
    a = cfg_dense.action
    for name, key in (("oft-merged", "oft"), ("cogvla", "cogvla")):
        p = loaded[name].params
        e[f"{key}_action_head"] = rel_err(_module(ActionHead, p["action_head"], ref["head_input"], a.head_hidden or w, a.dim,
                                                  a.head_blocks), ref[f"{key}_head_output"])
        e[f"{key}_proprio_projector"] = rel_err(_module(ProprioProjector, p["proprio_projector"], ref["proprio_input"], w, w)[:, 0],
                                                ref[f"{key}_proprio_output"])
    # the same weights whichever way the adapter arrives: merged by the converter or by PEFT
    from flax import traverse_util
    fa = traverse_util.flatten_dict(loaded["oft-base-merge"].params)
    fb = traverse_util.flatten_dict(loaded["oft-merged"].params)
    res["merged_vs_premerged_max_abs"] = float(max(np.max(np.abs(np.asarray(fa[k], np.float64) - np.asarray(fb[k], np.float64)))
                                                for k in fa))
    # the full converted models run end to end
    from cogvla_jax.model import make_apply, random_observation
    for name in ("oft-merged", "cogvla", "openvla-cogvla"):
        ld = loaded[name]
        out = np.asarray(make_apply(ld.config)(ld.params, random_observation(ld.config, 2)))
        res.setdefault("forward_finite", {})[name] = bool(np.isfinite(out).all()) and out.shape == (2, ld.config.action.chunk, ld.config.action.dim)
    res["converted_for_eval"] = os.path.join(ck, "oft-merged")
    res["timing"]["compare_s"] = round(time.perf_counter() - t2 - res["timing"]["convert_s"], 1)
    res["timing"]["total_s"] = round(time.perf_counter() - t0, 1)
    res["worst"] = max(e, key=e.get)
    write_json(out_json, res, indent=1)
    log(f"parity: worst relative error {e[res['worst']]:.2e} ({res['worst']}), {res['timing']}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the JSON to write")
    ap.add_argument("--keep", help="work directory to keep (fixtures and converted checkpoints); default: a temp dir")
    args = ap.parse_args(argv)
    try:
        run(args.out, args.keep, log=lambda m: print(m, file=sys.stderr, flush=True))
    except Exception as ex:  # noqa: BLE001 - recorded for the test to report
        write_json(args.out, {"error": f"{type(ex).__name__}: {ex}"})
        raise


if __name__ == "__main__":
    main()
