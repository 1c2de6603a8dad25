"""The model report behind ``cogvla info``: parameters per component (via jax.eval_shape, nothing
allocated), the visual tokens entering the LLM, the kept count per layer, and analytic FLOPs."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .catten import SeqLayout
from .common import dtype_of
from .config import CogVLAConfig
from .flops import breakdown, flops_per_sample
from .lfp import schedule_summary
from .llama import Llama
from .model import param_shapes, seq_layout
from .vision import VisionTower

# What each component is, in the order the report lists them.
COMPONENTS = {
    "vision_dino": "DINOv2 tower (blocks through the feature block)",
    "vision_siglip": "SigLIP tower (blocks through the feature block)",
    "agg_tokens": "EFA Step 1: aggregation tokens",
    "encoder_film": "EFA Step 1: Encoder-FiLM layers",
    "projectors": "projectors (per tower, or the dense fused one)",
    "gate": "EFA Step 2: instruction-conditioned gate",
    "llm": "Llama-2 decoder (embeddings, layers, final norm)",
    "lfp_routers": "LFP routers (LLM-FiLM + keep score)",
    "proprio_projector": "proprio projector",
    "action_head": "L1 regression action head",
}
# CogVLA's additions over the pretrained OpenVLA backbone, reported so users see their cost.
ADDITIONS = ("agg_tokens", "encoder_film", "gate", "lfp_routers", "proprio_projector", "action_head")


def component_of(path: tuple[str, ...]) -> str:
    top = path[0]
    if top in ("dino", "siglip"):
        if "film" in path:
            return "encoder_film"
        if path[-1] == "agg_tokens":
            return "agg_tokens"
        return f"vision_{top}"
    if top.startswith("projector"):
        return "projectors"
    if top == "llm":
        return "lfp_routers" if "router" in path else "llm"
    if top in COMPONENTS:
        return top
    raise KeyError(f"parameter {'/'.join(path)} belongs to no known component")


def _path_names(path) -> tuple[str, ...]:
    return tuple(getattr(k, "key", getattr(k, "name", str(k))) for k in path)


def param_counts(shapes) -> dict[str, int]:
    counts = {k: 0 for k in COMPONENTS}
    for path, leaf in jax.tree_util.tree_flatten_with_path(shapes)[0]:
        counts[component_of(_path_names(path))] += math.prod(leaf.shape)
    return {k: v for k, v in counts.items() if v}


def _count(tree) -> int:
    return sum(math.prod(x.shape) for x in jax.tree_util.tree_leaves(tree))


def reference_counts(cfg: CogVLAConfig) -> dict[str, int]:
    """Counts of the published architectures our parameters come from, built from the same
    modules in their full form via eval_shape: timm's whole ViT trunks (every block and the final
    norm; no classifier or MAP head) and HF's LlamaForCausalLM (with its untied lm_head)."""
    dt = dtype_of(cfg.param_dtype)
    rng = jax.random.PRNGKey(0)
    out = {}
    for tower in (cfg.dino, cfg.siglip):
        m = VisionTower(tower, num_agg=0, film=False, dtype=dt, param_dtype=dt, full=True)
        px = jnp.zeros((1, cfg.image_size, cfg.image_size, 3), jnp.float32)
        out[f"vision_{tower.name}_timm"] = _count(jax.eval_shape(m.init, rng, px))
    layout = SeqLayout(num_visual=1, num_proprio=0, num_prompt=1, num_action=1)
    llm = Llama(cfg.llm, dataclasses.replace(cfg.lfp, use_lfp=False), (None,) * cfg.llm.depth, "causal", layout,
                dt, dt, with_lm_head=True)
    tokens = jnp.zeros((1, layout.length), jnp.int32)
    causal_lm = lambda m, tok, valid, pm: m(m.embed(tok), valid, pm)  # embed, decode, lm_head
    out["llama_for_causal_lm"] = _count(jax.eval_shape(
        lambda: llm.init(rng, tokens, jnp.ones((1, layout.length), bool), jnp.ones((1, 1), bool), method=causal_lm)))
    return out


def report(cfg: CogVLAConfig) -> dict:
    counts = param_counts(param_shapes(cfg))
    refs = reference_counts(cfg)
    nv = cfg.num_visual_tokens
    layout = seq_layout(cfg)
    fl = breakdown(cfg)
    return {
        "config": cfg.name,
        "params_total": int(sum(counts.values())),
        "params": counts,
        "params_additions": {k: counts[k] for k in ADDITIONS if k in counts},
        "params_reference": refs,
        "visual_tokens_llm": nv,
        "visual_tokens_per_image": cfg.tokens_per_image,
        **schedule_summary(cfg),
        "lfp_eta": cfg.lfp.eta if cfg.lfp.use_lfp else None,
        "sequence_length": layout.length,
        "sequence_groups": dict(zip(("bos", "visual", "proprio", "prompt", "action", "stop"), layout.sizes)),
        "attention": cfg.attention,
        "flops_per_sample": flops_per_sample(cfg),
        "flops_breakdown": fl,
        "switches": {
            "use_agg_tokens": cfg.efa.use_agg_tokens, "encoder_film": cfg.efa.encoder_film, "use_gate": cfg.efa.use_gate,
            "use_lfp": cfg.lfp.use_lfp, "lfp_task_guided": cfg.lfp.task_guided, "lfp_selector": cfg.lfp.selector, "attention": cfg.attention,
            "dense_baseline": cfg.dense_baseline, "use_proprio": cfg.action.use_proprio,
        },
        "images": {"num_images": cfg.num_images, "image_size": cfg.image_size},
        "action_chunk": {"K": cfg.action.chunk, "D": cfg.action.dim, "readout_offset": cfg.action.readout_offset},
        "dtype": cfg.dtype, "param_dtype": cfg.param_dtype,
    }


def _human(n: float) -> str:
    for unit, div in (("T", 1e12), ("B", 1e9), ("M", 1e6), ("K", 1e3)):
        if abs(n) >= div:
            return f"{n / div:.3f}{unit}"
    return f"{n:.0f}"


def format_report(r: dict) -> str:
    lines = [f"config {r['config']}", "", "parameters (jax.eval_shape; nothing allocated)"]
    for k, v in r["params"].items():
        tag = "  + CogVLA addition" if k in r["params_additions"] else ""
        lines.append(f"  {k:<18} {v:>15,}  {_human(v):>9}  {COMPONENTS[k]}{tag}")
    lines.append(f"  {'total':<18} {r['params_total']:>15,}  {_human(r['params_total']):>9}")
    lines.append("  reference architectures (same modules, full published form):")
    for k, v in r["params_reference"].items():
        lines.append(f"    {k:<24} {v:>15,}  {_human(v):>9}")
    lines += ["", f"visual tokens entering the LLM: {r['visual_tokens_llm']} "
                  f"({r['images']['num_images']} images x {r['visual_tokens_per_image']})",
              f"sequence: {r['sequence_length']} tokens {r['sequence_groups']}, attention {r['attention']}",
              f"kept visual tokens per layer: {r['kept_per_layer']}",
              f"pruning layers: {r['pruning_layers'] or 'none'}; mean kept fraction {r['mean_keep_fraction']:.4f}"
              + (f" (eta {r['lfp_eta']:.4f})" if r["lfp_eta"] is not None else ""),
              "", f"forward FLOPs per sample (analytic): {_human(r['flops_per_sample'])}"]
    for k, v in r["flops_breakdown"].items():
        lines.append(f"  {k:<18} {_human(v):>9}")
    lines += ["", "switches: " + ", ".join(f"{k}={v}" for k, v in r["switches"].items())]
    return "\n".join(lines)


def xla_flops(cfg: CogVLAConfig) -> float:
    """XLA's cost-analysis FLOPs of the jitted forward at batch 1 (compiles; no parameters allocated)."""
    from .model import CogVLA, dummy_observation

    model = CogVLA(cfg)
    compiled = jax.jit(lambda p, o: model.apply({"params": p}, o)).lower(param_shapes(cfg), dummy_observation(cfg)).compile()
    ca = compiled.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0]
    return float(ca["flops"])


def run_forward(cfg: CogVLAConfig, seed: int = 0, repeats: int = 5) -> dict:
    """Initialize random parameters, run the jitted forward on a random batch of one, and time it."""
    import time

    import dataclasses

    from .model import init_params, make_apply, random_observation
    from .tokenizer import ByteTokenizer, tokenize_instructions

    params = init_params(cfg, jax.random.PRNGKey(seed))
    obs = random_observation(cfg, batch=1, seed=seed)
    if cfg.tokenizer == "byte":
        tokens, mask = tokenize_instructions(ByteTokenizer(), ["put the black bowl on the plate"], cfg.llm.max_prompt_tokens)
        obs = dataclasses.replace(obs, prompt_tokens=tokens, prompt_mask=mask)
        prompt = "byte-tokenized"
    else:
        # A SentencePiece vocabulary comes with a checkpoint; random ids exercise the same computation.
        prompt = f"{int(obs.prompt_mask.sum())} random token ids"
    apply = make_apply(cfg)
    t0 = time.perf_counter()
    actions = jax.block_until_ready(apply(params, obs))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(apply(params, obs))
        times.append(time.perf_counter() - t0)
    return {"device": str(jax.devices()[0].device_kind), "prompt": prompt, "compile_and_first_s": first,
            "latency_ms_median": 1e3 * float(np.median(times)), "action_chunk_shape": list(actions.shape),
            "first_action": [round(float(v), 4) for v in actions[0, 0]]}
