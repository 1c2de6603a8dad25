"""Tokenizers and the prompt.

Two tokenizers, one interface (``encode`` without BOS, ``bos_id``, ``eos_id``, ``pad_id``,
``vocab_size``):
  * ``SentencePieceTokenizer``: a ``tokenizer.model`` from a checkpoint directory (Llama weights
    need it); nothing is fetched from the network;
  * ``ByteTokenizer``: UTF-8 bytes, for configs trained from scratch.

Prompts are ``In: What action should the robot take to {instruction}?\\nOut: `` and are placed
right-aligned in a fixed bucket of ``llm.max_prompt_tokens`` (padding first), so the jitted model
compiles once for every instruction.
"""

from __future__ import annotations

import os
from typing import Protocol, Sequence

import numpy as np

from .types import InputError

PROMPT_TEMPLATE = "In: What action should the robot take to {instruction}?\nOut: "


def build_prompt(instruction: str) -> str:
    if not isinstance(instruction, str):
        raise InputError(f"instruction must be a str; got {type(instruction).__name__}")
    if not instruction.strip():
        raise InputError("instruction must be a non-empty string; got an empty or blank one")
    return PROMPT_TEMPLATE.format(instruction=instruction.strip())


class Tokenizer(Protocol):
    bos_id: int
    eos_id: int
    pad_id: int
    vocab_size: int

    def encode(self, text: str) -> list[int]: ...


class ByteTokenizer:
    """ids 0 pad, 1 BOS, 2 EOS, then the 256 byte values."""

    pad_id, bos_id, eos_id = 0, 1, 2
    offset = 3
    vocab_size = 256 + 3

    def encode(self, text: str) -> list[int]:
        return [b + self.offset for b in text.encode("utf-8")]

    def decode(self, ids: Sequence[int]) -> str:
        return bytes(i - self.offset for i in ids if i >= self.offset).decode("utf-8", errors="replace")


class SentencePieceTokenizer:
    """Llama's SentencePiece model. ``encode`` matches HF's LlamaTokenizer (legacy) without BOS."""

    def __init__(self, model_path: str):
        import sentencepiece as spm

        if not os.path.isfile(model_path):
            raise FileNotFoundError(f"SentencePiece model not found: {model_path} (expected a 'tokenizer.model' file)")
        self.sp = spm.SentencePieceProcessor(model_file=model_path)
        self.vocab_size = int(self.sp.get_piece_size())
        self.bos_id = int(self.sp.bos_id())
        self.eos_id = int(self.sp.eos_id())
        # Llama's model has no pad piece; padded slots are masked out, so any id will do: use unk.
        pad = int(self.sp.pad_id())
        self.pad_id = pad if pad >= 0 else int(self.sp.unk_id())

    @classmethod
    def from_dir(cls, ckpt_dir: str) -> "SentencePieceTokenizer":
        return cls(os.path.join(ckpt_dir, "tokenizer.model"))

    def encode(self, text: str) -> list[int]:
        return list(self.sp.encode(text))

    def decode(self, ids: Sequence[int]) -> str:
        return self.sp.decode(list(ids))


def load_tokenizer(kind: str, ckpt_dir: str | None = None) -> Tokenizer:
    if kind == "byte":
        return ByteTokenizer()
    if kind == "sentencepiece":
        if ckpt_dir is None:
            raise InputError("tokenizer 'sentencepiece' needs a checkpoint directory holding tokenizer.model")
        return SentencePieceTokenizer.from_dir(ckpt_dir)
    raise InputError(f"tokenizer must be 'byte' or 'sentencepiece'; got {kind!r}")


def tokenize_instructions(tok: Tokenizer, instructions: Sequence[str], max_tokens: int):
    """-> (tokens int32 (B, T), mask bool (B, T)); prompts right-aligned, padding first."""
    if isinstance(instructions, str):
        raise InputError("instructions must be a sequence of strings, one per sample; got a single str")
    tokens = np.full((len(instructions), max_tokens), tok.pad_id, np.int32)
    mask = np.zeros((len(instructions), max_tokens), bool)
    for i, instr in enumerate(instructions):
        ids = tok.encode(build_prompt(instr))
        if len(ids) > max_tokens:
            raise InputError(f"instruction {i} needs {len(ids)} prompt tokens, more than the bucket "
                             f"llm.max_prompt_tokens={max_tokens}; shorten it or raise the bucket: {instr!r}")
        if ids:
            tokens[i, max_tokens - len(ids):] = ids
            mask[i, max_tokens - len(ids):] = True
    return tokens, mask
