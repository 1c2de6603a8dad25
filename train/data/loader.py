"""Batches for the model from one dataset or a weighted mixture, in a deterministic, resumable order.

    loader = Loader([(spatial, 1.0), (goal, 0.5)], LoaderConfig.for_model(cfg, batch_size=32), tok, seed=0)
    batch = next(loader)                 # Batch(observation, actions, dataset_id)
    saved = loader.get_state()           # small int arrays: save them with orbax beside the params
    loader.set_state(saved)              # the next batch is the one that would have come

Order: each sample of a batch draws its dataset with the mixture weights (numpy, seeded by
(seed, step)); each dataset walks a fresh permutation of its chunk starts every epoch (seeded by
(seed, dataset, epoch)). The state is (seed, step, one cursor per dataset), so resuming needs
no replay. Images are gathered (JPEG-decoded for disk datasets), resized to the model resolution
(one jitted call per image size present), then one jitted transform normalizes actions and
proprio with each sample's dataset statistics and applies the training augmentations.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cogvla_jax import models
from cogvla_jax.statemlp import StateObservation
from cogvla_jax.tokenizer import tokenize_instructions
from cogvla_jax.types import Actions, Observation
from train.data import stats as stats_lib
from train.data.episodes import Episodes
from train.data.spec import CAMERAS, DataError
from train.data.transforms import (TransformConfig, chunk_starts, clean_chunk_starts, make_batch_transform,
                                   make_state_transform, stat_table)


@struct.dataclass
class Batch:
    observation: Observation    # images uint8 (B, N, S, S, 3), prompt tokens/mask (B, T), proprio (B, 8);
    #                             a StateObservation (privileged state (B, P) in place of images) for a state policy
    actions: Actions            # normalized (B, K, 7)
    dataset_id: jax.Array       # (B,) index into Loader.names


@dataclasses.dataclass(frozen=True)
class LoaderConfig:
    batch_size: int
    chunk: int                   # K: the current action and K-1 future ones
    image_size: int
    num_images: int = 2          # 1: the main camera; 2: main and wrist; 0: none (privileged only)
    max_prompt_tokens: int = 64
    augment: bool = True         # training augmentations (OpenVLA's: crop 0.9 area, color jitter)
    crop: bool = True
    color: bool = True
    center_crop: bool = False    # without augment: OFT's inference center crop
    shuffle: bool = True
    balance_weights: bool = False  # multiply mixture weights by each dataset's transitions (OpenVLA's option)
    privileged: bool = False     # batches of StateObservation: the privileged state, no images (state policies)
    privileged_norm: str = "q99"  # how the privileged state is normalized (stats.normalize_state)
    state_noise: float = 0.0     # privileged only: std of the noise added to the normalized state and proprio

    def __post_init__(self):
        for f in ("batch_size", "chunk", "image_size", "max_prompt_tokens"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise DataError(f"loader config field '{f}' must be a positive int; got {v!r}")
        if not (isinstance(self.state_noise, (int, float)) and not isinstance(self.state_noise, bool)
                and self.state_noise >= 0 and (self.privileged or self.state_noise == 0)):
            raise DataError(f"loader config field 'state_noise' must be a number >= 0, and 0 unless privileged=True; "
                            f"got {self.state_noise!r}")
        if self.num_images not in ((0,) if self.privileged else (1, 2)):
            raise DataError(f"loader config field 'num_images' must be {'0 with privileged=True' if self.privileged else '1 or 2'}"
                            f" (LIBERO data has cameras {list(CAMERAS)}); got {self.num_images!r}")

    @classmethod
    def for_model(cls, cfg, batch_size: int, **kw) -> "LoaderConfig":
        """The loader settings a model config implies (chunk, image size, cameras, prompt bucket)."""
        if cfg.action.dim != 7 or cfg.action.proprio_dim != 8:
            raise DataError(f"config '{cfg.name}': LIBERO data has 7-D actions and 8-D proprio; the config "
                            f"wants action.dim={cfg.action.dim}, action.proprio_dim={cfg.action.proprio_dim}")
        if models.is_state_policy(cfg):
            kw = {**kw, "augment": False}         # nothing to augment: no images
            return cls(batch_size=batch_size, chunk=cfg.action.chunk, image_size=1, num_images=0,
                       max_prompt_tokens=cfg.max_prompt_tokens, privileged=True, privileged_norm=cfg.state_norm,
                       state_noise=float(cfg.state_noise), **kw)
        return cls(batch_size=batch_size, chunk=cfg.action.chunk, image_size=cfg.image_size,
                   num_images=cfg.num_images, max_prompt_tokens=cfg.llm.max_prompt_tokens, **kw)


def _as_mixture(sources) -> list[tuple[Episodes, float]]:
    if isinstance(sources, Episodes):
        sources = [sources]
    out = []
    for i, s in enumerate(sources):
        ep, w = (s, 1.0) if isinstance(s, Episodes) else s
        if not isinstance(ep, Episodes):
            raise DataError(f"mixture entry {i}: expected an Episodes source or (Episodes, weight); got {type(ep).__name__}")
        if not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise DataError(f"mixture entry {i} ({ep.name!r}): weight must be a positive finite number; got {w!r}")
        out.append((ep, float(w)))
    if not out:
        raise DataError("mixture: no datasets given")
    names = [e.name for e, _ in out]
    if len(set(names)) != len(names):
        raise DataError(f"mixture: dataset names must be unique (statistics are keyed by name); got {names}")
    return out


class Loader:
    def __init__(self, sources, config: LoaderConfig, tokenizer, seed: int = 0, statistics: dict | None = None):
        mix = _as_mixture(sources)
        self.config, self.tokenizer, self.seed = config, tokenizer, int(seed)
        self.sources = [e for e, _ in mix]
        self.names = [e.name for e in self.sources]
        for e in self.sources:
            if config.privileged and e.privileged is None:
                raise DataError(f"dataset {e.name!r} ({e.where}) holds no privileged simulator state, which a state "
                                f"policy reads: train it on in-memory demonstrations (cogvla train --in-memory SUITE)")
            if config.num_images and not e.has_frames:
                raise DataError(f"dataset {e.name!r} ({e.where}) holds no camera frames (collected without "
                                f"rendering): only a state policy can train on it")
        K = config.chunk
        self.starts = []
        for e in self.sources:
            st = chunk_starts(e.lengths, K)
            if e.kick_count is not None:      # DART noise on every M-th step: only the chunks it spared
                n_all, st = len(st), clean_chunk_starts(st, e.kick_count, K)
                if n_all and not len(st):
                    raise DataError(f"dataset {e.name!r} ({e.where}): every one of its {n_all} chunks of K={K} steps "
                                    f"saw a DART kick: kick every M >= {K} steps (--demo-noise-every)")
            if len(st) == 0:
                raise DataError(f"dataset {e.name!r} ({e.where}): no episode has {K} steps for a K={K} action "
                                f"chunk (an empty dataset for this chunk size)")
            self.starts.append(st)
        w = np.asarray([wt for _, wt in mix], np.float64)
        if config.balance_weights:
            w = w * np.asarray([e.num_steps for e in self.sources], np.float64)
        self.weights = w / w.sum()
        # statistics: given (e.g. an OpenVLA/OFT checkpoint's dataset_statistics.json) or the datasets' own
        if statistics is not None:
            missing = [n for n in self.names if n not in statistics]
            if missing:
                raise DataError(f"statistics: no entry for dataset(s) {missing}; the file has {sorted(statistics)}")
            for n in self.names:
                stats_lib.validate_entry(statistics[n], n)
            self.statistics = {n: statistics[n] for n in self.names}
        else:
            self.statistics = {e.name: e.get_statistics() for e in self.sources}
        if config.privileged:
            dims = {n: len(self.statistics[n].get("privileged", {}).get("q01", [])) for n in self.names}
            want = {e.name: e.privileged.shape[1] for e in self.sources}
            if dims != want:
                raise DataError(f"statistics: the privileged state's entries have {dims} dimensions; the datasets "
                                f"have {want}")
        self._stats = stat_table([self.statistics[n] for n in self.names], privileged=config.privileged)
        # prompts: tokenized once per distinct (lowercased) instruction
        self._tok, self._tok_mask, self._ep_of_step = [], [], []
        for e in self.sources:
            texts = [t.lower() for t in e.instruction]
            uniq = sorted(set(texts))
            try:
                tok, msk = tokenize_instructions(tokenizer, uniq, config.max_prompt_tokens)
            except ValueError as err:
                raise DataError(f"dataset {e.name!r}: {err}") from None
            pos = {t: i for i, t in enumerate(uniq)}
            ep_row = np.asarray([pos[t] for t in texts], np.int64)
            self._tok.append(tok[ep_row])
            self._tok_mask.append(msk[ep_row])
            self._ep_of_step.append(e.episode_of_step())
        self.transform = make_batch_transform(TransformConfig(
            image_size=config.image_size, augment=config.augment, crop=config.crop, color=config.color,
            center_crop=config.center_crop))
        self.step = 0
        self.cursor = np.zeros(len(self.sources), np.int64)
        self._perms: dict = {}

    # ----- order -----
    def _perm(self, s: int, epoch: int) -> np.ndarray:
        key = (self.seed, s, epoch)
        if key not in self._perms:
            n = len(self.starts[s])
            if len(self._perms) > 4 * len(self.sources):
                self._perms.clear()
            self._perms[key] = (np.random.default_rng(key).permutation(n) if self.config.shuffle else np.arange(n))
        return self._perms[key]

    def _draw(self, step: int, cursor: np.ndarray):
        """(dataset per sample (B,), flat step index per sample (B,), next cursor)."""
        B, S = self.config.batch_size, len(self.sources)
        rng = np.random.default_rng((self.seed, 1 << 20, step))
        src = rng.choice(S, size=B, p=self.weights) if S > 1 else np.zeros(B, np.int64)
        idx = np.empty(B, np.int64)
        cursor = cursor.copy()
        for s in range(S):
            sel = np.flatnonzero(src == s)
            n = len(self.starts[s])
            for j in sel:
                c = int(cursor[s])
                idx[j] = self.starts[s][self._perm(s, c // n)[c % n]]
                cursor[s] += 1
        return src, idx, cursor

    # ----- state -----
    def fingerprint(self) -> int:
        h = hashlib.sha1(repr([(n, len(st)) for n, st in zip(self.names, self.starts)]).encode())
        h.update(repr((self.config.chunk, self.config.shuffle, self.weights.round(12).tolist())).encode())
        return int.from_bytes(h.digest()[:7], "little")

    def get_state(self) -> dict:
        """The iterator's position as int64 arrays (an orbax-saveable PyTree)."""
        return {"seed": np.asarray(self.seed, np.int64), "step": np.asarray(self.step, np.int64),
                "cursor": self.cursor.copy(), "fingerprint": np.asarray(self.fingerprint(), np.int64)}

    def set_state(self, state: dict, other_data: str = "error") -> bool:
        """Continue from ``get_state()``'s dict. Saved for other data (the fingerprint differs):
        ``other_data="error"`` raises; ``"restart"`` keeps the seed and the step but starts every
        dataset's sample order afresh (its old cursor would index episodes that are not these).
        -> whether the saved order was kept."""
        for k in ("seed", "step", "cursor", "fingerprint"):
            if k not in state:
                raise DataError(f"loader state: missing key {k!r} (expected seed, step, cursor, fingerprint)")
        if other_data not in ("error", "restart"):
            raise ValueError(f"other_data must be 'error' or 'restart'; got {other_data!r}")
        cur = np.asarray(state["cursor"], np.int64)
        if cur.shape != self.cursor.shape:
            raise DataError(f"loader state: 'cursor' has shape {cur.shape}; expected {self.cursor.shape}")
        same = int(state["fingerprint"]) == self.fingerprint()
        if not same and other_data == "error":
            raise DataError("loader state: it was saved for another mixture (datasets, sizes, chunk or weights "
                            f"differ); this loader has datasets {self.names}")
        self.seed, self.step = int(state["seed"]), int(state["step"])
        self.cursor = cur.copy() if same else np.zeros_like(self.cursor)
        return same

    # ----- batches -----
    def __iter__(self):
        return self

    def __next__(self) -> Batch:
        src, idx, self.cursor = self._draw(self.step, self.cursor)
        batch = self.make_batch(src, idx, self.step)
        self.step += 1
        return batch

    def _gather(self, src: np.ndarray, idx: np.ndarray):
        """The columns every batch has: raw state (B, 8), action chunks (B, K, 7), prompt tokens and
        mask (B, T); and, per dataset present, (dataset, its batch rows, its step indices)."""
        K, B, T = self.config.chunk, len(idx), self.config.max_prompt_tokens
        state = np.empty((B, 8), np.float32)
        actions = np.empty((B, K, 7), np.float32)
        tokens = np.empty((B, T), np.int32)
        mask = np.empty((B, T), bool)
        groups = []
        for s in np.unique(src):
            sel = np.flatnonzero(src == s)
            e, i = self.sources[s], idx[sel]
            state[sel] = e.state[i]
            actions[sel] = e.action[i[:, None] + np.arange(K)]
            eps = self._ep_of_step[s][i]
            tokens[sel], mask[sel] = self._tok[s][eps], self._tok_mask[s][eps]
            groups.append((s, sel, i))
        return state, actions, tokens, mask, groups

    def make_batch(self, src: np.ndarray, idx: np.ndarray, step: int) -> Batch:
        """The batch of the given (dataset, chunk start) samples; augmentation keyed by (seed, step)."""
        cfg = self.config
        if cfg.privileged:
            return self._state_batch(src, idx, step)
        B = len(idx)
        cams = CAMERAS[: cfg.num_images]
        state, actions, tokens, mask, groups = self._gather(src, idx)
        images = None
        for s, sel, i in groups:
            e = self.sources[s]
            # gather this dataset's frames for the whole batch shape (padded), so the resize compiles
            # once per image size, not per number of samples
            full = np.concatenate([i, np.repeat(i[:1], B - len(i))])
            frames = jnp.stack([jnp.asarray(e.images[c].take(full)) for c in cams], axis=1)
            frames = _resize(frames, cfg.image_size)
            pos = np.concatenate([sel, np.full(B - len(sel), -1)])
            images = _scatter(images if images is not None else jnp.zeros_like(frames), frames, jnp.asarray(pos))
        st = {k: jnp.asarray(v[src]) for k, v in self._stats.items()}
        imgs, proprio, acts = self.transform(self._step_key(step), images, jnp.asarray(state), jnp.asarray(actions), st)
        obs = Observation(images=imgs, prompt_tokens=jnp.asarray(tokens), prompt_mask=jnp.asarray(mask),
                          proprio=proprio)
        return Batch(observation=obs, actions=Actions(acts), dataset_id=jnp.asarray(src, jnp.int32))

    def _step_key(self, step: int):
        """The random key of one step's batch (image augmentation, state noise): (seed, step)."""
        return jax.random.fold_in(jax.random.PRNGKey(self.seed), step)

    def _state_batch(self, src: np.ndarray, idx: np.ndarray, step: int) -> Batch:
        """A state policy's batch: the privileged state in place of images; with ``state_noise``,
        Gaussian noise keyed by (seed, step) on the normalized state's varying entries and the proprio."""
        state, actions, tokens, mask, groups = self._gather(src, idx)
        priv = np.empty((len(idx), self.sources[0].privileged.shape[1]), np.float32)
        for s, sel, i in groups:
            priv[sel] = self.sources[s].privileged[i]
        st = {k: jnp.asarray(v[src]) for k, v in self._stats.items()}
        priv, proprio, acts = make_state_transform(self.config.privileged_norm)(jnp.asarray(priv), jnp.asarray(state),
                                                                               jnp.asarray(actions), st)
        if self.config.state_noise > 0:
            priv, proprio = _state_noise(self._step_key(step), priv, proprio, st["s_q99"] - st["s_q01"], st["p_q99"] - st["p_q01"],
                                         jnp.float32(self.config.state_noise))
        obs = StateObservation(state=priv, prompt_tokens=jnp.asarray(tokens), prompt_mask=jnp.asarray(mask),
                               proprio=proprio)
        return Batch(observation=obs, actions=Actions(acts), dataset_id=jnp.asarray(src, jnp.int32))


@jax.jit
def _state_noise(key, priv, proprio, s_span, p_span, std):
    """priv + std * N(0, 1) where the privileged entry varies in the data (constant and padded
    entries stay as they are), and the same for the proprio."""
    ks, kp = jax.random.split(key)
    priv = priv + std * jax.random.normal(ks, priv.shape) * (s_span > 1e-6)
    proprio = proprio + std * jax.random.normal(kp, proprio.shape) * (p_span > 1e-6)
    return priv, proprio


@functools.partial(jax.jit, static_argnums=1)
def _resize(frames, size: int):
    from train.data import augment
    B, N = frames.shape[:2]
    x = augment.resize(frames.reshape(B * N, *frames.shape[2:]), size)
    return x.reshape(B, N, *x.shape[1:])


@jax.jit
def _scatter(images, frames, pos):
    """images[pos[j]] = frames[j] where pos[j] >= 0 (padding rows are dropped)."""
    B = images.shape[0]
    tgt = jnp.where(pos >= 0, pos, B)                   # out of range: dropped by mode="drop"
    return images.at[tgt].set(frames, mode="drop")


def parse_mixture(text: str) -> list[tuple[str, float]]:
    """'libero_spatial_no_noops:1,libero_goal_no_noops:0.5' -> [(name, weight), ...]."""
    out = []
    for item in [t for t in text.split(",") if t.strip()]:
        name, _, w = item.strip().partition(":")
        try:
            weight = float(w) if w else 1.0
        except ValueError:
            raise DataError(f"mixture {text!r}: weight of {name!r} must be a number; got {w!r}") from None
        out.append((name, weight))
    if not out:
        raise DataError(f"mixture {text!r}: expected name[:weight],name[:weight],...")
    return out


def open_mixture(spec: str | Sequence[tuple[str, float]], data_dir: str) -> list[tuple[Episodes, float]]:
    """Open each named dataset of a mixture under ``data_dir`` (an unknown name lists the known ones)."""
    from train.data import rlds
    items = parse_mixture(spec) if isinstance(spec, str) else list(spec)
    return [(rlds.open_dataset(name, data_dir), w) for name, w in items]
