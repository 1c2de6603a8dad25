"""Policies for closed-loop evaluation: a callable from one batch of observations to an action chunk.

    policy = CheckpointPolicy.from_dir("runs/tiny")            # a training run or a parameter checkpoint
    chunk = policy(frames, state, instructions)                  # (B, K, 7) environment actions

The episode loop (``eval/rollout.py``) talks to every policy through one interface, ``Policy``:
``reset(task_ids=, init_ids=, seed=)`` when a batch of episodes starts, and ``act(PolicyInput)``
-> (B, K, 7) environment actions, with ``chunk`` (K) and ``needs_frames`` (render the cameras
for it, or not). Four kinds go through the same loop:

* ``CheckpointPolicy``: a CogVLA checkpoint (below), or a state policy's (``state-mlp``: it reads
  the privileged state, ``PolicyInput.privileged``, in place of the cameras);
* ``FunctionPolicy(fn, chunk)``: any callable ``fn(frames, state, instructions) -> (B, K, 7)``;
* ``ExpertPolicy(env)``: the scripted expert, which reads the simulator state (privileged) and
  keeps its phase machine's memory between queries;
* ``RandomPolicy(chunk, seed)``: uniform actions in [-1, 1] and a random gripper, a floor;
* ``ReplayPolicy``: recorded demonstration actions replayed open loop (the diagnostic ladder's
  first rung, ``eval/ladder.py``).

``frames`` are the environment's rendered cameras, uint8 (B, 2, H, W, 3) (agentview, wrist);
``state`` is its (B, 8) LIBERO state (eef position, axis-angle, finger joints); ``instructions``
are the B task strings. Preprocessing is the training loader's, function for function
(``train/data/transforms.py``): frames resized to the model resolution with the same resize, the
0.9-area center crop when the model was trained with random crops (as OpenVLA evaluates), the
state standardized and BOUNDS_Q99-normalized with the checkpoint's statistics, the instruction
lowercased and tokenized into the same prompt bucket. The model's normalized chunk is
unnormalized with the same statistics and its gripper mapped to the environment's command
(-1 open, +1 close), binarized.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from cogvla_jax import models
from cogvla_jax.statemlp import StateObservation
from cogvla_jax.tokenizer import load_tokenizer, tokenize_instructions
from cogvla_jax.types import Observation
from train.data import augment
from train.data import stats as stats_lib
from train.data.transforms import gripper_to_env, proprio_of


class PolicyError(ValueError):
    """A policy cannot serve these observations (wrong shapes, unknown dataset); the message says why."""


@dataclasses.dataclass(frozen=True)
class PolicyInput:
    """One query: what the policy may look at."""

    frames: jax.Array | None     # (B, 2, H, W, 3) uint8 agentview + wrist; None unless needs_frames
    state: jax.Array             # (B, 8) eef position, eef axis-angle, finger joints (LIBERO's state)
    instructions: list[str]      # (B,)
    task_ids: np.ndarray         # (B,) within the suite
    env_state: object            # envs.env.State: the full simulator state (privileged policies only)
    privileged: jax.Array | None = None  # (B, P) ``Env.privileged``; None unless the policy needs_privileged


class Policy:
    """The interface of ``eval.rollout``; subclasses set ``name``, ``chunk`` and ``needs_frames``."""

    name = "policy"
    chunk = 1
    needs_frames = True
    needs_privileged = False

    def reset(self, *, task_ids: np.ndarray, init_ids: np.ndarray, seed: int) -> None:
        """A new batch of episodes starts (stateless policies ignore it)."""

    def act(self, inp: PolicyInput) -> jax.Array:
        raise NotImplementedError(f"{type(self).__name__}.act is not implemented")

    def describe(self) -> dict:
        return {"name": self.name, "chunk": self.chunk}


class FunctionPolicy(Policy):
    """Any callable ``fn(frames, state, instructions) -> (B, K, 7)`` environment actions."""

    def __init__(self, fn, chunk: int, name: str = "function", needs_frames: bool = True):
        if not callable(fn):
            raise PolicyError(f"FunctionPolicy: fn must be callable, got {type(fn).__name__}")
        self.fn, self.chunk, self.name, self.needs_frames = fn, int(chunk), name, needs_frames

    def act(self, inp: PolicyInput) -> jax.Array:
        return self.fn(inp.frames, inp.state, inp.instructions)


class ExpertPolicy(Policy):
    """The scripted expert (``envs/experts.py``) as a policy: one action per query, from the
    simulator state. Its memory (primitive, phase, timer) is kept here between queries."""

    name, chunk, needs_frames = "expert", 1, False

    def __init__(self, env):
        self.env, self._memory = env, None

    def reset(self, *, task_ids, init_ids, seed):
        from envs.experts import ExpertState

        self._memory = ExpertState.zeros(len(task_ids))

    def act(self, inp: PolicyInput) -> jax.Array:
        if self._memory is None:
            raise PolicyError("ExpertPolicy.act before reset")
        a, st = self.env.expert_action(inp.env_state.replace(expert=self._memory))
        self._memory = st.expert
        return a[:, None]


class ReplayPolicy(Policy):
    """Recorded actions replayed open loop: the episode that starts from (task, initial state) gets
    that demonstration's actions, indexed by the environment's step count (``State.t``, which
    the wait steps leave at 0), ``chunk`` at a time. Past a demonstration's end the arm holds
    still and the gripper keeps its last command. ``sequences``: {(task, init): (L, 7) actions}."""

    name, needs_frames = "replay", False

    def __init__(self, sequences: dict, chunk: int = 8):
        if not sequences:
            raise PolicyError("ReplayPolicy: no recorded episodes")
        self.sequences = {(int(t), int(i)): np.asarray(a, np.float32) for (t, i), a in sequences.items()}
        for k, a in self.sequences.items():
            if a.ndim != 2 or a.shape[1] != 7 or len(a) == 0:
                raise PolicyError(f"ReplayPolicy: episode (task, init) {k}: expected (L>0, 7) actions, got {a.shape}")
        self.chunk, self._table = int(chunk), None

    def reset(self, *, task_ids, init_ids, seed):
        missing = [(int(t), int(i)) for t, i in zip(task_ids, init_ids) if (int(t), int(i)) not in self.sequences]
        if missing:
            raise PolicyError(f"ReplayPolicy: no recorded episode for (task, init) {missing[:5]}")
        seqs = [self.sequences[(int(t), int(i))] for t, i in zip(task_ids, init_ids)]
        L = max(len(a) for a in seqs) + self.chunk
        table = np.zeros((len(seqs), L, 7), np.float32)
        for b, a in enumerate(seqs):
            table[b, :len(a)] = a
            table[b, len(a):, 6] = a[-1, 6]          # hold: a still arm, the last gripper command
        self._table = table

    def act(self, inp: PolicyInput) -> jax.Array:
        if self._table is None:
            raise PolicyError("ReplayPolicy.act before reset")
        t = np.minimum(np.asarray(inp.env_state.t), self._table.shape[1] - self.chunk)
        idx = t[:, None] + np.arange(self.chunk)[None]
        return jnp.asarray(np.take_along_axis(self._table, idx[..., None], 1))


class RandomPolicy(Policy):
    """Uniform arm actions in [-1, 1] and a random open/close gripper, seeded per batch."""

    name, needs_frames = "random", False

    def __init__(self, chunk: int = 8, seed: int = 0):
        self.chunk, self.seed, self._key = int(chunk), int(seed), None

    def reset(self, *, task_ids, init_ids, seed):
        self._key = jax.random.PRNGKey(np.uint32(self.seed * 1_000_003 + seed))

    def act(self, inp: PolicyInput) -> jax.Array:
        self._key, k = jax.random.split(self._key)
        return _random_chunk(k, len(inp.instructions), self.chunk)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _random_chunk(key, b: int, k: int):
    ka, kg = jax.random.split(key)
    arm = jax.random.uniform(ka, (b, k, 6), jnp.float32, -1.0, 1.0)
    grip = jnp.where(jax.random.bernoulli(kg, 0.5, (b, k, 1)), 1.0, -1.0)
    return jnp.concatenate([arm, grip], -1)


class CheckpointPolicy(Policy):
    needs_frames = True
    needs_privileged = False

    def __init__(self, loaded, dataset: str | None = None):
        cfg = loaded.config
        if loaded.lora is not None:
            raise PolicyError("CheckpointPolicy takes merged parameters: load with merge_lora=True")
        names = sorted(loaded.statistics)
        if not names:
            raise PolicyError(f"checkpoint {loaded.path} has no dataset statistics, so its actions cannot be "
                              f"unnormalized: it is a pretrained model's import (cogvla convert --from openvla); "
                              f"fine-tune it first (cogvla train --set train.init=DIR)")
        if dataset is None:
            if len(names) != 1:
                raise PolicyError(f"the checkpoint has statistics for {names}; name the dataset whose "
                                  f"normalization to use (--dataset)")
            dataset = names[0]
        if dataset not in loaded.statistics:
            raise PolicyError(f"dataset {dataset!r}: the checkpoint's statistics have {names}")
        # one device, plainly placed: restored arrays carry the training mesh's NamedSharding, and
        # mixing it with the simulator's single-device arrays would recompile per query
        dev = jax.devices()[0]
        self.cfg, self.params, self.dataset = cfg, jax.device_put(loaded.params, dev), dataset
        self.center_crop = loaded.augment_crop
        self.tokenizer = load_tokenizer(cfg.tokenizer, loaded.path)   # checkpoint.load checked tokenizer.model
        st = loaded.statistics[dataset]
        self._a = {k: jnp.asarray(v) for k, v in stats_lib.arrays(st, "action").items()}
        self._p = {k: jnp.asarray(v) for k, v in stats_lib.arrays(st, "proprio").items()}
        self.state_policy = models.is_state_policy(cfg)
        if self.state_policy:
            if "privileged" not in st:
                raise PolicyError(f"checkpoint {loaded.path}: a state policy, but its statistics for {dataset!r} "
                                  f"have no 'privileged' group to normalize the simulator state with")
            self._s = {k: jnp.asarray(v) for k, v in stats_lib.arrays(st, "privileged").items()}
            self.needs_frames, self.needs_privileged = False, True
        self._apply = models.make_apply(cfg)
        self._prompts: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.name = (f"{cfg.name} ({loaded.source}{'' if loaded.step is None else f', step {loaded.step}'}"
                     f"{', moving average' if loaded.weights == 'ema' else ''})")
        self.loaded = loaded

    @classmethod
    def from_dir(cls, path: str, dataset: str | None = None, step: int | None = None) -> "CheckpointPolicy":
        from train.checkpoint import load

        return cls(load(path, step=step), dataset)

    @property
    def chunk(self) -> int:
        return self.cfg.action.chunk

    def describe(self) -> dict:
        ld = self.loaded
        return {"name": self.name, "chunk": self.chunk, "config": self.cfg.name, "checkpoint": ld.path,
                "source": ld.source, "step": ld.step, "weights": ld.weights, "dataset": self.dataset,
                "center_crop": self.center_crop}

    def act(self, inp: PolicyInput) -> jax.Array:
        if self.state_policy:
            if inp.privileged is None:
                raise PolicyError("a state policy needs PolicyInput.privileged (the loop fills it when needs_privileged)")
            return _to_env(self._apply(self.params, self.state_observation(inp.privileged, inp.state, inp.instructions)), self._a)
        return self(inp.frames, inp.state, inp.instructions)

    def state_observation(self, privileged, state, instructions) -> StateObservation:
        """A state policy's StateObservation (the loader's normalization of state and proprio)."""
        b = np.shape(privileged)[0]
        if np.shape(privileged) != (b, self.cfg.state_dim):
            raise PolicyError(f"privileged state must be (B, {self.cfg.state_dim}); got {np.shape(privileged)}")
        if np.shape(state) != (b, 8) or len(instructions) != b:
            raise PolicyError(f"state must be (B={b}, 8) and instructions {b}; got {np.shape(state)}, {len(instructions)}")
        s, p = _preprocess_state(jnp.asarray(privileged, jnp.float32), jnp.asarray(state, jnp.float32), self._s, self._p,
                                 self.cfg.state_norm)
        tok, msk = self._tokens(instructions)
        return StateObservation(state=s, prompt_tokens=jnp.asarray(tok), prompt_mask=jnp.asarray(msk), proprio=p)

    def _tokens(self, instructions):
        miss = sorted({s.lower() for s in instructions} - set(self._prompts))
        if miss:
            tok, msk = tokenize_instructions(self.tokenizer, miss, models.max_prompt_tokens(self.cfg))
            self._prompts.update({s: (tok[i], msk[i]) for i, s in enumerate(miss)})
        rows = [self._prompts[s.lower()] for s in instructions]
        return np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])

    def observation(self, frames, state, instructions) -> Observation:
        """The model's Observation for these environment observations (the loader's preprocessing)."""
        cfg = self.cfg
        if self.state_policy:
            raise PolicyError(f"config '{cfg.name}' is a state policy: it reads the privileged state, not frames "
                              f"(CheckpointPolicy.act, or state_observation)")
        frames = jnp.asarray(frames)
        b = frames.shape[0]
        if frames.ndim != 5 or frames.shape[1] < cfg.num_images or frames.shape[-1] != 3 or frames.dtype != jnp.uint8:
            raise PolicyError(f"frames must be uint8 (B, >= {cfg.num_images} cameras, H, W, 3); got {frames.dtype} {frames.shape}")
        if np.shape(state) != (b, 8):
            raise PolicyError(f"state must be (B={b}, 8) (eef position, axis-angle, 2 finger joints); got {np.shape(state)}")
        if len(instructions) != b:
            raise PolicyError(f"instructions: expected {b}, got {len(instructions)}")
        images, proprio = _preprocess(frames[:, :cfg.num_images], jnp.asarray(state, jnp.float32), self._p,
                                      cfg.image_size, self.center_crop)
        tok, msk = self._tokens(instructions)
        return Observation(images=images, prompt_tokens=jnp.asarray(tok), prompt_mask=jnp.asarray(msk), proprio=proprio)

    def normalized(self, frames, state, instructions) -> jax.Array:
        """The model's normalized (B, K, 7) chunk."""
        return self._apply(self.params, self.observation(frames, state, instructions))

    def __call__(self, frames, state, instructions) -> jax.Array:
        """(B, K, 7) actions in the environment's convention."""
        return _to_env(self.normalized(frames, state, instructions), self._a)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _preprocess(frames, state, p, size: int, center_crop: bool):
    b, n = frames.shape[:2]
    x = augment.resize(frames.reshape(b * n, *frames.shape[2:]), size)
    if center_crop:
        x = augment.center_crop(x)
    return x.reshape(b, n, *x.shape[1:]), _normalized_proprio(state, p)


def _normalized_proprio(state, p):
    """(B, 8) raw state -> the loader's BOUNDS_Q99-normalized proprio, float32."""
    proprio = stats_lib.normalize(proprio_of(state, jnp), p["q01"], p["q99"], p["mask"], p["min"], p["max"], jnp)
    return proprio.astype(jnp.float32)


@functools.partial(jax.jit, static_argnums=4)
def _preprocess_state(privileged, state, s, p, norm: str):
    priv = stats_lib.normalize_state(privileged, s, norm, jnp)
    return priv.astype(jnp.float32), _normalized_proprio(state, p)


@jax.jit
def _to_env(normalized, a):
    act = stats_lib.unnormalize(normalized, a["q01"], a["q99"], a["mask"], jnp)
    return act.at[..., 6].set(gripper_to_env(act[..., 6], jnp))
