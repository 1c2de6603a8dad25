"""``cogvla convert``: OpenVLA, OpenVLA-OFT and CogVLA PyTorch checkpoints -> our parameter checkpoint.

    convert("openvla-oft", src="oft_run/", base="openvla-7b/", out="ckpt/")   # OFT run + its base model

Kinds and their default target configs:
  openvla      an HF OpenVLA model (model*.safetensors): towers, fused projector and Llama; for
               fine-tuning. Into ``openvla-7b`` (CogVLA: the EFA / LFP modules, the proprio projector
               and the action head are newly initialized) or ``dense-openvla-7b``.
  openvla-oft  an OFT run: merged model*.safetensors (or --base + lora_adapter/), the L1 action head
               and proprio projector files, the vision backbone file when trained with FiLM.
               Into ``dense-openvla-7b`` with the read-out offset -1.
  cogvla       a CogVLA run: as OFT, plus the vision backbone file (aggregation tokens, Encoder-FiLM,
               LoRA'd towers) and non_lora_trainables (gate, per-tower projectors, LFP routers).
               Into ``cogvla-7b`` with the released code's semantics (docs/weights.md).

Every source tensor is read exactly once or listed as deliberately unused with its reason; every
target parameter is filled or listed as newly initialized; shapes are checked. LoRA is merged
(W + scale * B @ A) or, with ``keep_lora``, kept as our LoRA factors where our LoRA scheme has them.
"""

from __future__ import annotations

import dataclasses
import os
import re

import numpy as np

from train.checkpoint import read_json

from . import keymap
from .source import SourceError, Tensor, component_files, read_adapter, read_component, read_safetensors, \
    safetensors_files

KINDS = ("openvla", "openvla-oft", "cogvla")
DEFAULT_CONFIG = {"openvla": "openvla-7b", "openvla-oft": "dense-openvla-7b", "cogvla": "cogvla-7b"}
REPORT_FILE = "conversion.json"


class ConvertError(ValueError):
    """The source does not fit the target config, or holds tensors nothing accounts for."""


@dataclasses.dataclass
class Report:
    kind: str
    src: str
    base: str | None
    config: str
    derived: list = dataclasses.field(default_factory=list)     # (config field, value, why)
    mapped: list = dataclasses.field(default_factory=list)      # (target, origin, transform, lora)
    new: list = dataclasses.field(default_factory=list)         # (target, why)
    unused: list = dataclasses.field(default_factory=list)      # (origin, why)
    lora: dict = dataclasses.field(default_factory=dict)
    notes: list = dataclasses.field(default_factory=list)
    out: str | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def text(self) -> str:
        """The mapping report, with runs of blocks and layers folded into ranges."""
        lines = [f"cogvla convert --from {self.kind}: {self.src}" + (f" (base {self.base})" if self.base else ""),
                 f"target config: {self.config}"]
        for f, v, why in self.derived:
            lines.append(f"  config {f} = {v!r}  ({why})")
        lines.append(f"\nmapped: {len(self.mapped)} target parameters")
        lines += _fold([f"  {t} <- {o} [{tr}{', ' + lo if lo else ''}]" for t, o, tr, lo in self.mapped])
        lines.append(f"\nnewly initialized: {len(self.new)}")
        lines += _fold([f"  {t}  ({why})" for t, why in self.new])
        lines.append(f"\nunused source tensors: {len(self.unused)}")
        by_reason: dict[str, list] = {}
        for o, why in self.unused:
            by_reason.setdefault(why, []).append(o)
        for why, origins in by_reason.items():
            lines.append(f"  {len(origins)} x {why}:")
            lines += [f"    {k}" for k in _fold(list(dict.fromkeys(_squash(o) for o in origins)))]
        if self.lora:
            lines.append(f"\nLoRA: {self.lora}")
        for n in self.notes:
            lines.append(f"note: {n}")
        if self.out:
            lines.append(f"\nwrote {self.out}")
        return "\n".join(lines)


_NUM = re.compile(r"(?<=blocks_)\d+|(?<=layers_)\d+|(?<=blocks\.)\d+|(?<=layers\.)\d+|(?<=mlp_resnet_blocks_)\d+")


def _fold(lines: list[str]) -> list[str]:
    """Lines that differ only in block / layer indices -> one line with {a..b} ranges."""
    groups: dict[str, list] = {}
    order = []
    for ln in lines:
        nums = _NUM.findall(ln)
        pattern = _NUM.sub("#", ln)
        if pattern not in groups:
            groups[pattern] = []
            order.append(pattern)
        groups[pattern].append(tuple(int(n) for n in nums))
    out = []
    for pat in order:
        idx = groups[pat]
        if len(idx) == 1 or not idx[0]:
            out += [_fill(pat, i) for i in idx] if idx[0] else [pat]
            continue
        firsts = sorted({i[0] for i in idx})
        out.append(pat.replace("#", _ranges(firsts), 1).replace("#", "*") if all(len(set(i)) == 1 for i in idx)
                   else pat.replace("#", _ranges(firsts)))
    return out


_WHOLE = re.compile(r"^(.*?(?:\.blocks\.\d+|\.layers\.\d+|\.attn_pool|\.norm))\..*$")


def _squash(origin: str) -> str:
    """file:key -> file:module.* for the tensors of a block, a layer or a head (unused lists only)."""
    return _WHOLE.sub(r"\1.*", origin)


def _fill(pat, nums):
    for n in nums:
        pat = pat.replace("#", str(n), 1)
    return pat


def _ranges(ns: list[int]) -> str:
    parts, start = [], ns[0]
    for a, b in zip(ns, ns[1:] + [None]):
        if b != a + 1:
            parts.append(str(start) if start == a else f"{start}..{a}")
            start = b
    return "{" + ",".join(parts) + "}"


# ----------------------------------------------------------------------------- the source table

@dataclasses.dataclass
class _Source:
    tensors: dict[str, Tensor]
    file_pairs: dict                 # LoRA pairs inside component files (the wrapped vision backbone)
    adapter: object | None
    merged: bool                     # the model weights already have the adapter merged
    superseded: list
    components: dict[str, str]
    config_json: dict | None


def _read(kind: str, src: str, base: str | None, step: int | None) -> _Source:
    for flag, d in (("--src", src), ("--base", base)):
        if d is not None and not os.path.isdir(d):
            raise SourceError(f"{flag} {d}: {'a file, not a directory' if os.path.exists(d) else 'no such directory'} "
                              f"(expected the checkpoint's directory, with its model*.safetensors)")
    comps = component_files(src, step)
    adapter = read_adapter(src)
    src_files = safetensors_files(src)
    if kind == "openvla":
        if comps or adapter:
            raise SourceError(f"--src {src} holds {sorted(comps) + (['lora_adapter/'] if adapter else [])}: a fine-tuned "
                              f"run; use --from openvla-oft or --from cogvla")
        if base is not None:
            raise SourceError("--base is for fine-tuned runs (--from openvla-oft / cogvla); an OpenVLA model is "
                              "read from --src alone")
    if kind == "cogvla" and "non_lora_trainables" not in comps and not src_files:
        raise SourceError(f"--src {src}: a CogVLA run needs non_lora_trainables--*checkpoint.pt (the gate, the per-tower "
                          f"projectors and the LFP routers) or merged model*.safetensors; found neither")
    if base is not None:
        model_dir, files = base, safetensors_files(base)
        if not files:
            raise SourceError(f"--base {base}: no model*.safetensors (the pretrained OpenVLA the run started from)")
    elif src_files:
        model_dir, files = src, src_files
    else:
        raise SourceError(f"--src {src}: no model*.safetensors. A run saved without merging (CogVLA's recipe) has only "
                          f"the adapter and component files: pass --base DIR, the OpenVLA checkpoint it was fine-tuned from")
    tensors: dict[str, Tensor] = {}
    superseded = []
    if base is not None and src_files:
        superseded += [(f"{os.path.relpath(f, src)}", "--base is given: the adapter is applied to --base's weights, "
                                                      "not to these merged ones") for f in src_files]
    for f in files:
        t = read_safetensors(f, model_dir)
        dup = set(t) & set(tensors)
        if dup:
            raise SourceError(f"{f}: tensors {sorted(dup)[:3]} are also in another shard")
        tensors.update(t)
    if not tensors:
        raise SourceError(f"{model_dir}: the safetensors files hold no tensors")
    file_pairs = {}
    for name, path in comps.items():
        t, pairs = read_component(name, path, src)
        for k, v in t.items():
            if k in tensors:
                superseded.append((tensors[k].origin, f"superseded by {os.path.basename(path)}"))
            tensors[k] = v
        file_pairs.update(pairs)
    cfg_path = os.path.join(src, "config.json")
    config_json = read_json(cfg_path, "model config") if os.path.exists(cfg_path) else None
    merged = adapter is not None and base is None
    return _Source(tensors, file_pairs, adapter, merged, superseded, comps, config_json)


# ----------------------------------------------------------------------------- the target config

def _derive(kind: str, cfg, s: _Source, explicit: dict, report: Report):
    """Config fields that the source decides (vocabulary rows, token counts, the released code's
    semantics), unless given with --set."""
    changes: dict[str, tuple] = {}
    t = s.tensors
    emb = t.get("language_model.model.embed_tokens.weight")
    if emb is not None:
        changes["llm.vocab_size"] = (emb.shape[0], "rows of language_model.model.embed_tokens.weight (OpenVLA pads to a multiple of 64)")
    if kind in ("openvla-oft", "cogvla"):
        changes["action.readout_offset"] = (-1, "the released code reads the hidden state before each action token")
        if "proprio_projector" not in s.components:
            changes["action.use_proprio"] = (False, "the run has no proprio_projector file")
    if kind == "cogvla":
        changes["efa.t_tokens"] = ("prompt+special", "the released code conditions on BOS, prompt and stop embeddings")
        changes["lfp.film_pool"] = ("proprio+prompt", "the released LLM-FiLM pools the proprio token and the prompt")
        changes["lfp.film_into_layer"] = (False, "in the released code LLM-FiLM only shapes the keep scores")
        agg = t.get("vision_backbone.featurizer.agg_tokens")
        if agg is not None:
            changes["efa.num_agg_tokens"] = (agg.shape[-2], "vision_aggr_featurizer's token count")
        gate = t.get("aggregation_router.router.0.weight")
        if gate is not None:
            changes["efa.gate_hidden"] = (gate.shape[0], "aggregation_router.router.0's width")
    sizes = _sizes(cfg, s)
    clash = [f"{f}={explicit[f]} (the source: {v}, {why})" for f, (v, why) in sizes.items()
             if f in explicit and str(explicit[f]).strip() != str(v)]
    if clash:
        raise ConvertError("--set disagrees with the source's sizes: " + "; ".join(clash)
                           + " (drop these --set: the converter reads them from the source)")
    changes.update(sizes)
    from cogvla_jax.config import override
    apply = {}
    for f, (v, why) in changes.items():
        if f in explicit:
            continue
        cur = cfg
        for part in f.split("."):
            cur = getattr(cur, part)
        if cur != v:
            apply[f] = v
            report.derived.append((f, v, why))
    if not apply:
        return cfg
    return override(cfg, {k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in apply.items()})


def _blocks(t: dict, prefix: str) -> int:
    """How many blocks (or layers) under ``prefix`` the source holds: one more than the largest index."""
    pat = re.compile(re.escape(prefix) + r"\.(\d+)\.")
    idx = [int(m[1]) for m in map(pat.match, t) if m]
    return max(idx) + 1 if idx else 0


def _sizes(cfg, s: _Source) -> dict[str, tuple]:
    """The sizes the source's tensors decide: each tower's width, patch size, MLP width and depth, the
    decoder's width, MLP width, depth and (from config.json) head count."""
    t, out = s.tensors, {}
    for tw, prefix in keymap.TOWERS.items():
        pe = t.get(f"{prefix}.patch_embed.proj.weight")
        if pe is None:
            continue
        out[f"{tw}.width"] = (pe.shape[0], f"{prefix}.patch_embed.proj.weight's output channels")
        out[f"{tw}.patch_size"] = (pe.shape[-1], f"{prefix}.patch_embed.proj.weight's kernel")
        fc1 = t.get(f"{prefix}.blocks.0.mlp.fc1.weight")
        if fc1 is not None:
            out[f"{tw}.mlp_dim"] = (fc1.shape[0], f"{prefix}.blocks.0.mlp.fc1.weight's output features")
        n, tower = _blocks(t, f"{prefix}.blocks"), getattr(cfg, tw)
        full = f"{prefix}.norm.weight" in t     # a whole timm tower (OpenVLA's, CogVLA's), not one cut after its feature block
        if n and (full or n not in (tower.depth, tower.blocks_used)):
            out[f"{tw}.depth"] = (n, f"{prefix} holds blocks 0..{n - 1}" + (" and its final norm" if full else ""))
    emb = t.get("language_model.model.embed_tokens.weight")
    if emb is not None:
        out["llm.width"] = (emb.shape[1], "columns of language_model.model.embed_tokens.weight")
    gp = t.get("language_model.model.layers.0.mlp.gate_proj.weight")
    if gp is not None:
        out["llm.mlp_dim"] = (gp.shape[0], "language_model.model.layers.0.mlp.gate_proj.weight's output features")
    n = _blocks(t, "language_model.model.layers")
    if n:
        out["llm.depth"] = (n, f"language_model.model.layers.0..{n - 1}")
    tc = (s.config_json or {}).get("text_config")
    if isinstance(tc, dict) and isinstance(tc.get("num_attention_heads"), int):
        out["llm.num_heads"] = (tc["num_attention_heads"], "config.json text_config.num_attention_heads")
    return out


def _check_llm(cfg, config_json: dict | None, report: Report, explicit: set):
    tc = (config_json or {}).get("text_config")
    if not isinstance(tc, dict):
        if "llm.num_heads" not in explicit:
            raise ConvertError("the source has no config.json with a text_config, and the decoder's head count cannot be "
                               "read from tensor shapes: put the model's config.json beside its safetensors, or pass "
                               f"--set llm.num_heads=N (config '{cfg.name}' has {cfg.llm.num_heads})")
        report.notes.append(f"config.json has no text_config: the decoder's head count is --set's {cfg.llm.num_heads}")
        return
    want = {"hidden_size": cfg.llm.width, "num_hidden_layers": cfg.llm.depth, "num_attention_heads": cfg.llm.num_heads,
            "intermediate_size": cfg.llm.mlp_dim}
    bad = {k: (tc[k], v) for k, v in want.items() if k in tc and tc[k] != v}
    kv = tc.get("num_key_value_heads")
    if kv is not None and kv != tc.get("num_attention_heads", kv):
        bad["num_key_value_heads"] = (kv, cfg.llm.num_heads)
    for k, ours in (("rms_norm_eps", cfg.llm.rms_eps), ("rope_theta", cfg.llm.rope_theta)):
        if k in tc and abs(float(tc[k]) - ours) > 1e-12 * max(1.0, abs(ours)):
            bad[k] = (tc[k], ours)
    if bad:
        raise ConvertError(f"config.json text_config does not match config '{cfg.name}': "
                           + ", ".join(f"{k} {a} (config: {b})" for k, (a, b) in bad.items())
                           + " (grouped-query attention is not supported)" * ("num_key_value_heads" in bad))


# ----------------------------------------------------------------------------- convert

def convert(kind: str, src: str, out: str, config: str | None = None, overrides: dict | None = None,
            base: str | None = None, keep_lora: bool = False, step: int | None = None, seed: int = 0,
            statistics: str | None = None, allow_new: bool = False, overwrite: bool = False) -> Report:
    import configs
    from cogvla_jax.common import dtype_of
    from cogvla_jax.model import param_shapes
    from flax import traverse_util
    from train import checkpoint as ckpt_lib
    from train import lora as lora_lib
    from train.config import LoRAConfig
    from train.data import stats as stats_lib

    if kind not in KINDS:
        raise ConvertError(f"--from must be one of {KINDS}; got {kind!r}")
    if os.path.exists(out) and not overwrite:
        raise ConvertError(f"--out {out} exists; pass --overwrite to replace it")
    src, base = os.path.abspath(src), (os.path.abspath(base) if base else None)
    name = config or DEFAULT_CONFIG[kind]
    cfg = configs.get(name, overrides)
    report = Report(kind, src, base, name)
    s = _read(kind, src, base, step)
    cfg = _derive(kind, cfg, s, dict(overrides or {}), report)
    _check_llm(cfg, s.config_json, report, set(overrides or {}))
    if keep_lora and s.merged:
        raise ConvertError(f"--keep-lora: the weights in {src} already have lora_adapter/ merged in; pass --base DIR "
                           f"(the model it was fine-tuned from) to keep the adapter unmerged")

    shapes = traverse_util.flatten_dict(param_shapes(cfg))
    pdt = dtype_of(cfg.param_dtype)
    used: set[str] = set()
    params, lora_tree = {}, {}
    new, mismatched = [], []
    pairs_used: set[tuple] = set()    # ("file" | "adapter", module) of every LoRA pair read
    adapter = s.adapter
    swapped = False
    for path, sd in shapes.items():
        cands, how = keymap.source_name(path)
        key = next((c for c in cands if c in s.tensors), None)
        if key is None:
            new.append(path)
            continue
        t = s.tensors[key]
        want = tuple(sd.shape)
        if keymap.transformed_shape(t.shape, how) != want:
            mismatched.append(f"{'/'.join(path)} {want} <- {t.origin} {t.shape} [{how}]")
            continue
        used.add(key)
        a = keymap.transform(t.load(), how)
        if path[:2] == ("gate", "fc2"):   # the released gate's column 0 weighs DINOv2; ours SigLIP
            a = a[..., ::-1]
            swapped = True
        lo = ""
        mod = keymap.lora_target(path)
        pair, scale = None, None
        if mod is not None and mod in s.file_pairs:
            if adapter is None:
                raise ConvertError(f"{s.file_pairs[mod].origin}: LoRA factors but no lora_adapter/adapter_config.json "
                                   f"to give their scale (alpha / r)")
            pair, scale = s.file_pairs[mod], adapter.scale
            pairs_used.add(("file", mod))
        elif mod is not None and adapter is not None and mod in adapter.pairs:
            pairs_used.add(("adapter", mod))
            if not s.merged:
                pair, scale = adapter.pairs[mod], adapter.scale
        if pair is not None:
            if pair.b.shape[0] != a.shape[1] or pair.a.shape[1] != a.shape[0]:
                raise ConvertError(f"{pair.origin}: LoRA A {pair.a.shape} / B {pair.b.shape} do not fit {t.origin} {t.shape}")
            # our factors: a (in, r) = PEFT's A transposed, b (r, out) = B transposed, scale applied at use
            factors = {"a": np.asarray(pair.a, np.float32).T.copy(), "b": np.asarray(pair.b, np.float32).T.copy()}
            if keep_lora and lora_lib.is_target(path):
                lora_tree[path[:-1] + ("a",)], lora_tree[path[:-1] + ("b",)] = factors["a"], factors["b"]
                lo = "LoRA kept"
            else:   # merged in fp32 (train.lora.merge keeps the kernel's dtype), then cast below
                a = np.asarray(lora_lib.merge({"kernel": np.asarray(a, np.float32)}, factors, scale)["kernel"])
                lo = "LoRA merged" + (" (not a LoRA target here)" if keep_lora else "")
        params[path] = np.asarray(a).astype(pdt)
        report.mapped.append(("/".join(path), t.origin, how + (", columns swapped" if path[:2] == ("gate", "fc2") else ""), lo))
    if mismatched:
        raise ConvertError(f"{len(mismatched)} shape mismatch(es) between the source and config '{cfg.name}' "
                           f"(pick another --config or --set its fields):\n  " + "\n  ".join(mismatched[:20]))
    lacking = [p for p in new if _why_new(p, kind).startswith("a module the source lacks")]
    if lacking and not allow_new:
        raise ConvertError(f"{len(lacking)} parameter(s) of config '{cfg.name}' have no source tensor, though an {kind} "
                           f"checkpoint holds them (a partial or wrong --src? pass --allow-new to initialize them): "
                           + ", ".join(_fold(["/".join(p) for p in lacking])[:12]))
    if new and not (kind == "openvla" or allow_new):
        raise ConvertError(f"{len(new)} parameter(s) of config '{cfg.name}' have no source tensor, which a fine-tuned "
                           f"{kind} run should hold (wrong --config? pass --allow-new to initialize them): "
                           + ", ".join(_fold(["/".join(p) for p in new])[:12]))

    # every source tensor: read, or unused for a stated reason
    unknown = []
    for k, t in sorted(s.tensors.items()):
        if k in used:
            continue
        why = keymap.unused_reason(k, cfg)
        if why is None:
            unknown.append(t.origin)
        else:
            report.unused.append((t.origin, why))
    report.unused += s.superseded
    for k, t in sorted((adapter.plain if adapter else {}).items()):
        # PEFT saves a target's base weight beside its factors when the target is an output layer (lm_head)
        why = keymap.unused_reason(k, cfg)
        if why is None:
            unknown.append(t.origin + " (a non-LoRA tensor in the adapter: modules_to_save is not supported)")
        else:
            report.unused.append((t.origin, "PEFT's copy of a base weight: " + why))
    for where, pairs in (("file", s.file_pairs), ("adapter", adapter.pairs if adapter else {})):
        for mod, p in sorted(pairs.items()):
            if (where, mod) in pairs_used:
                if where == "adapter" and s.merged:
                    report.unused.append((p.origin, "already merged into the model's safetensors"))
                continue
            if where == "adapter" and mod in s.file_pairs:
                report.unused.append((p.origin, "superseded by the vision backbone file's own LoRA factors"))
                continue
            why = keymap.unused_reason(mod + ".weight", cfg)
            if why is None:
                unknown.append(p.origin)
            else:
                report.unused.append((p.origin, "LoRA of an unused module: " + why))
    if unknown:
        raise ConvertError(f"{len(unknown)} source tensor(s) fit no parameter of config '{cfg.name}' and no known-unused "
                           f"rule: " + ", ".join(_fold(unknown)[:12]))

    if new:
        from cogvla_jax.model import init_params
        import jax
        wanted = set(new)
        fresh = init_params(cfg, jax.random.PRNGKey(seed), only=wanted.__contains__)
        for p in new:
            params[p] = np.asarray(fresh[p]).astype(pdt)
            report.new.append(("/".join(p), _why_new(p, kind)))
    if swapped:
        report.notes.append("gate/fc2: columns swapped (PyTorch's aggregation_router weighs DINOv2 in column 0, ours SigLIP)")
    if adapter is not None:
        report.lora = {"where": adapter.where, "rank": adapter.rank, "alpha": adapter.alpha, "scale": adapter.scale,
                       "mode": "already merged in the model files" if s.merged else ("kept" if keep_lora else "merged")}
    lora_cfg = LoRAConfig(rank=adapter.rank, alpha=adapter.scale * adapter.rank) if lora_tree else None

    # statistics, tokenizer
    stats = {}
    stats_path = statistics or os.path.join(src, ckpt_lib.STATS_FILE)
    if os.path.exists(stats_path) or statistics:
        stats = stats_lib.load(stats_path, cfg.action.dim, cfg.action.proprio_dim)
    elif kind != "openvla":
        raise ConvertError(f"--src {src}: no dataset_statistics.json (needed to unnormalize actions); pass --statistics FILE")
    else:
        report.notes.append("no dataset_statistics.json: the checkpoint has no statistics (fine-tune it before evaluating)")
    tok = next((p for p in (os.path.join(d, "tokenizer.model") for d in (src, base) if d) if os.path.exists(p)), None)
    if cfg.tokenizer == "sentencepiece" and tok is None:
        raise ConvertError(f"config '{cfg.name}' uses the SentencePiece tokenizer; --src has no tokenizer.model")
    if cfg.tokenizer != "sentencepiece":
        tok = None

    full = traverse_util.unflatten_dict(params)
    ckpt_lib.check_params(full, cfg, "converted parameters")
    report.out = os.path.abspath(out)
    ckpt_lib.write_params_checkpoint(
        out, cfg, full, stats, lora=traverse_util.unflatten_dict(lora_tree) if lora_tree else None, lora_cfg=lora_cfg,
        tokenizer_path=tok, source=f"{kind}:{src}", augment_crop=kind != "openvla",
        data={"converted_from": kind, "src": src, "base": base}, overwrite=overwrite,
        extra_json={REPORT_FILE: report.to_dict()})
    return report


def _why_new(path: tuple, kind: str) -> str:
    k = "/".join(path)
    what = ("the L1 action head" if k.startswith("action_head") else "the proprio projector" if k.startswith("proprio_projector")
            else "an LFP router" if "/router/" in k else "Encoder-FiLM" if "/film/" in k
            else "the aggregation tokens" if k.endswith("agg_tokens") else "the gate" if k.startswith("gate")
            else "a per-tower projector" if k.startswith("projector_") else "a module the source lacks")
    return f"{what}: not in an {kind} checkpoint" if kind == "openvla" else f"{what}: not in the source (--allow-new)"
