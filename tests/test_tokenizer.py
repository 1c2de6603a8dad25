import numpy as np
import pytest

from cogvla_jax.tokenizer import (PROMPT_TEMPLATE, ByteTokenizer, SentencePieceTokenizer, build_prompt, load_tokenizer,
                                  tokenize_instructions)
from cogvla_jax.types import InputError


def test_prompt_format():
    assert build_prompt("open the drawer") == "In: What action should the robot take to open the drawer?\nOut: "
    assert PROMPT_TEMPLATE.endswith("\nOut: ")


def test_byte_tokenizer_roundtrip_and_right_alignment():
    tok = ByteTokenizer()
    ids = tok.encode("pick up the bowl")
    assert tok.decode(ids) == "pick up the bowl" and min(ids) >= tok.offset
    tokens, mask = tokenize_instructions(tok, ["a", "put the bowl on the plate"], 96)
    assert tokens.shape == mask.shape == (2, 96) and tokens.dtype == np.int32
    for row, m in zip(tokens, mask):
        n = int(m.sum())
        assert m[-n:].all() and not m[:-n].any()  # padding first, prompt last
        assert (row[:-n] == tok.pad_id).all()
    assert tok.decode(tokens[1][mask[1]]) == build_prompt("put the bowl on the plate")


def test_sentencepiece_from_checkpoint_dir(tmp_path):
    spm = pytest.importorskip("sentencepiece")
    corpus = ["in what action should the robot take to put the bowl on the plate out",
              "open the top drawer of the cabinet", "turn on the stove and put the moka pot on it"] * 50
    spm.SentencePieceTrainer.train(sentence_iterator=iter(corpus), model_prefix=str(tmp_path / "tokenizer"),
                                   vocab_size=64, model_type="bpe", bos_id=1, eos_id=2, unk_id=0, pad_id=-1,
                                   minloglevel=2)
    tok = load_tokenizer("sentencepiece", str(tmp_path))
    assert isinstance(tok, SentencePieceTokenizer) and (tok.bos_id, tok.eos_id) == (1, 2) and tok.vocab_size == 64
    ids = tok.encode("open the drawer")
    assert ids and tok.decode(ids) == "open the drawer" and tok.bos_id not in ids
    tokens, mask = tokenize_instructions(tok, ["open the drawer"], 64)
    assert mask.sum() == len(tok.encode(build_prompt("open the drawer")))


def test_tokenizer_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="tokenizer.model"):
        load_tokenizer("sentencepiece", str(tmp_path))
    with pytest.raises(InputError, match="checkpoint directory"):
        load_tokenizer("sentencepiece")
    with pytest.raises(InputError, match="sequence of strings"):
        tokenize_instructions(ByteTokenizer(), "put the bowl", 64)
    with pytest.raises(InputError, match="non-empty"):
        build_prompt("")
