"""The committed checkpoint ``checkpoints/small-spatial`` (issue "Policies that learn"): it fits the
repository's limits, says what trained it, and, through ``cogvla demo``'s step 4 run by
eval/selfcheck.py in the background, succeeds on held-out evaluation states on the CPU."""

from __future__ import annotations

import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, "checkpoints", "small-spatial")
MAX_BYTES = 25 * 1000 * 1000
MAX_PARAMS = 12_000_000


def _json(*parts):
    with open(os.path.join(SHIPPED, *parts)) as f:
        return json.load(f)


def test_shipped_checkpoint_fits_the_repository_and_names_its_training():
    assert os.path.isdir(SHIPPED), f"{SHIPPED} is missing: the shipped checkpoint is part of the repository"
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(SHIPPED) for f in fs)
    assert size <= MAX_BYTES, f"{SHIPPED} holds {size / 1e6:.1f} MB; the limit is {MAX_BYTES / 1e6:.0f} MB"
    meta = _json("checkpoint.json")
    assert meta["format"] == "cogvla-params" and meta["model"]["name"] == "small" and meta["lora"] is None
    mem = meta["data"]["in_memory"]
    # trained on the training initial states, so that scoring it on the evaluation states is honest
    assert mem["split"] == "train" and mem["suite"] == "spatial" and not mem["privileged"]
    run = _json("training", "run.json")
    assert run["config"]["model"] == meta["model"], "training/run.json's model differs from checkpoint.json's"
    assert run["data"]["in_memory"] == mem
    assert "cogvla_spatial" in _json("dataset_statistics.json")
    with open(os.path.join(SHIPPED, "TRAINED.md")) as f:
        prov = f.read()
    # the card the run recorded (run.json's device), named as such
    assert "tools/gpu_learn.sh train" in prov and run["device"] in prov, \
        f"TRAINED.md must give the command and the card ({run['device']!r}, from training/run.json)"


def test_shipped_checkpoint_loads_within_the_parameter_limit():
    import jax
    import numpy as np

    from train import checkpoint as ckpt_lib

    ld = ckpt_lib.load(SHIPPED)
    leaves = jax.tree_util.tree_leaves(ld.params)
    n = sum(int(np.prod(x.shape)) for x in leaves)
    assert n == _json("training", "run.json")["parameters"]["trainable"]
    assert n <= MAX_PARAMS, f"{n:,} parameters; the shipped checkpoint may have at most {MAX_PARAMS:,}"
    assert all(bool(np.isfinite(np.asarray(x, np.float32)).all()) for x in leaves)
    assert ld.step == _json("checkpoint.json")["step"] and ld.augment_crop


@pytest.mark.background
def test_shipped_checkpoint_succeeds_on_held_out_states_on_the_cpu(eval_report):
    r = eval_report["shipped"]
    assert r is not None, "cogvla demo's step 4 found no shipped checkpoint"
    assert r["config"] == "small" and r["suite"] == "spatial"
    assert r["episodes"] == 20 and sorted(t["index"] for t in r["tasks"]) == list(range(10))
    # 16 of 20 for run 10 (shipped 2026-12-25), 15 for runs 5 and 7 (README; 7 for run 2); a random
    # policy gets none. Eight leave room for floating point between CPUs and for a checkpoint
    # replaced by a weaker one, without letting a broken loop pass.
    assert r["successes"] >= 8, f"the shipped checkpoint succeeded on {r['successes']} of 20 held-out episodes"
