"""``cogvla serve`` (eval/serve.py, eval/wire.py): the protocol against openpi's own client
(``openpi-client==0.1.2`` from PyPI, installed without its numpy<2 pin into a cache beside the
venv), our ``RemotePolicy`` through the evaluation loop's interface, batching without
recompiling, and bad payloads: each a clear error, and the server keeps serving."""

from __future__ import annotations

import os
import subprocess
import sys

import msgpack
import numpy as np
import pytest

from eval.policy import PolicyError, PolicyInput
from eval.remote import RemotePolicy
from eval.serve import PolicyServer, buckets
from eval.wire import WireError, packb, unpackb

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OPENPI_CLIENT = "openpi-client==0.1.2"
CHUNK = 4


def _reference(frames, state, prompts):
    """A deterministic policy that depends on every input: frames' means, the state, the prompt."""
    frames, state = np.asarray(frames, np.float32), np.asarray(state, np.float32)
    b = frames.shape[0]
    f = frames.mean(axis=(2, 3, 4))                                   # (B, 2)
    p = np.array([sum(map(ord, s)) % 97 for s in prompts], np.float32)[:, None]
    base = np.concatenate([state[:, :5] + f[:, :1] / 255.0, f[:, 1:] / 255.0, p / 97.0], axis=1)   # (B, 7)
    return base[:, None, :] * (1.0 + np.arange(CHUNK, dtype=np.float32))[None, :, None]


class _Counting:
    def __init__(self):
        self.sizes = []

    def __call__(self, frames, state, prompts):
        self.sizes.append(len(prompts))
        return _reference(frames, state, prompts)


@pytest.fixture(scope="module")
def server():
    fn = _Counting()
    srv = PolicyServer(fn, CHUNK, port=0, max_batch=8, max_message_bytes=64 * 1024, metadata={"policy": {"name": "reference"}})
    srv.start()
    srv.fn_calls = fn
    yield srv
    srv.stop()


def _obs(rng, size=32, prompt="put the bowl on the plate"):
    return {"observation/image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "observation/wrist_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
            "observation/state": rng.normal(size=8).astype(np.float32), "prompt": prompt}


def _expected(o):
    return _reference(np.stack([o["observation/image"], o["observation/wrist_image"]])[None],
                      o["observation/state"][None], [o["prompt"]])[0]


def test_wire_round_trips_arrays_and_refuses_forged_buffers():
    x = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "s": np.float64(2.5), "t": "text", "n": [1, 2]}
    y = unpackb(packb(x))
    assert y["a"].dtype == np.float32 and np.array_equal(y["a"], x["a"]) and y["s"] == 2.5 and y["t"] == "text"
    forged = msgpack.packb({b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": "<f4", b"shape": [100]})
    with pytest.raises(WireError, match="need 400"):
        unpackb(forged)
    with pytest.raises(WireError, match="malformed msgpack"):
        unpackb(b"\xc1\xff\x00")
    with pytest.raises(WireError, match="object"):
        packb({"x": np.array([object()], dtype=object)})
    assert buckets(8) == [1, 2, 4, 8] and buckets(6) == [1, 2, 4, 6] and buckets(1) == [1]


def test_remote_policy_matches_the_in_process_policy_and_batches(server):
    rng = np.random.default_rng(0)
    pol = RemotePolicy(f"127.0.0.1:{server.port}")
    try:
        assert pol.chunk == CHUNK and pol.metadata["protocol"] == 1
        obs = [_obs(rng) for _ in range(5)]
        frames = np.stack([np.stack([o["observation/image"], o["observation/wrist_image"]]) for o in obs])
        state = np.stack([o["observation/state"] for o in obs])
        prompts = [o["prompt"] + str(i) for i, o in enumerate(obs)]
        server.fn_calls.sizes.clear()
        got = np.asarray(pol.act(PolicyInput(frames=frames, state=state, instructions=prompts, task_ids=np.zeros(5, int),
                                             env_state=None)))
        np.testing.assert_allclose(got, _reference(frames, state, prompts), rtol=1e-6)
        # every batch the policy saw is a bucket size: no shape the jitted policy has not compiled
        assert set(server.fn_calls.sizes) <= set(server.buckets)
    finally:
        pol.close()


@pytest.fixture(scope="module")
def openpi_client_path():
    """openpi-client from PyPI, unchanged, without its dependencies (it pins numpy<2; the modules
    it needs import with ours), cached beside the venv."""
    target = os.path.join(ROOT, ".venv", "extra", OPENPI_CLIENT.replace("==", "-"))
    if not os.path.isdir(os.path.join(target, "openpi_client")):
        r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", target,
                            OPENPI_CLIENT], capture_output=True, text=True)
        assert r.returncode == 0, f"pip could not install {OPENPI_CLIENT}: {r.stderr[-2000:]}"
    return target


def test_openpi_client_talks_to_the_server_unchanged(server, openpi_client_path):
    """openpi's WebsocketClientPolicy, in a subprocess with only its package added, gets the same
    chunks as the in-process policy, and a bad observation raises its RuntimeError with our message."""
    script = f"""
import json, sys, numpy as np
from openpi_client import websocket_client_policy as wcp
c = wcp.WebsocketClientPolicy(host="127.0.0.1", port={server.port})
meta = c.get_server_metadata()
rng = np.random.default_rng(1)
out = []
for i in range(3):
    o = {{"observation/image": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
         "observation/wrist_image": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
         "observation/state": rng.normal(size=8).astype(np.float32), "prompt": "task %d" % i}}
    r = c.infer(o)
    out.append({{"obs": {{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in o.items()}},
                "actions": r["actions"].tolist(), "dtype": str(r["actions"].dtype), "timing": r["server_timing"]}})
try:
    c.infer({{"observation/image": np.zeros((32, 32), np.uint8)}})
    err = None
except RuntimeError as e:
    err = str(e)
r = c.infer(o)   # still served after the error
print(json.dumps({{"meta_chunk": meta["chunk"], "out": out, "err": err, "after": r["actions"].tolist()}}))
"""
    env = dict(os.environ, PYTHONPATH=openpi_client_path)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    import json

    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["meta_chunk"] == CHUNK
    for item in res["out"]:
        o = {k: np.asarray(v, np.uint8 if "image" in k else np.float32) if k != "prompt" else v for k, v in item["obs"].items()}
        assert item["dtype"] == "float32"
        np.testing.assert_allclose(np.asarray(item["actions"]), _expected(o), rtol=1e-6)
        assert {"queue_ms", "infer_ms", "batch"} <= set(item["timing"])
    assert res["err"] is not None and "observation keys" in res["err"] and "missing" in res["err"]
    np.testing.assert_allclose(np.asarray(res["after"]), np.asarray(res["out"][-1]["actions"]), rtol=1e-6)


def _raw(server):
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None, legacy=True)
    unpackb(ws.recv(timeout=30))
    return ws


@pytest.mark.parametrize("payload, match", [
    (b"\xc1\x00garbage", "malformed msgpack"),
    ("a text frame", "binary msgpack"),
    (packb([1, 2, 3]), "must be a map"),
    (packb({"prompt": "x"}), "missing"),
    ("wrong_shape", "observation/image: expected a uint8 array \\(H, W, 3\\)"),
    ("wrong_dtype", "observation/state: expected a float array \\(8,\\)"),
    ("long_prompt", "prompt: expected an instruction of 1..512"),
    ("mismatched", "must have one shape"),
    ("oversize", "the limit is 65536"),
])
def test_bad_payloads_get_a_clear_error_and_the_connection_keeps_serving(server, payload, match):
    rng = np.random.default_rng(2)
    good = _obs(rng)
    if payload == "wrong_shape":
        payload = packb({**good, "observation/image": np.zeros((32, 32), np.uint8)})
    elif payload == "wrong_dtype":
        payload = packb({**good, "observation/state": np.zeros(7, np.float32)})
    elif payload == "long_prompt":
        payload = packb({**good, "prompt": "x" * 513})
    elif payload == "mismatched":
        payload = packb({**good, "observation/wrist_image": np.zeros((16, 16, 3), np.uint8)})
    elif payload == "oversize":
        payload = packb({**good, "observation/image": np.zeros((160, 160, 3), np.uint8)})
    ws = _raw(server)
    try:
        ws.send(payload)
        r = ws.recv(timeout=30)
        assert isinstance(r, str) and r.startswith("cogvla serve: "), r
        import re

        assert re.search(match, r), r
        ws.send(packb(good))
        ok = unpackb(ws.recv(timeout=30))
        np.testing.assert_allclose(ok["actions"], _expected(good), rtol=1e-6)
    finally:
        ws.close()


def test_a_message_far_over_the_limit_closes_only_its_connection(server):
    from websockets.exceptions import ConnectionClosed

    ws = _raw(server)
    ws.send(b"\0" * (4 * server.max_message_bytes + 1))
    with pytest.raises(ConnectionClosed):
        ws.recv(timeout=30)
    ws = _raw(server)      # the server still serves
    good = _obs(np.random.default_rng(3))
    ws.send(packb(good))
    np.testing.assert_allclose(unpackb(ws.recv(timeout=30))["actions"], _expected(good), rtol=1e-6)
    ws.close()


def test_remote_policy_reports_an_unreachable_server_and_the_server_checks_its_arguments():
    with pytest.raises(PolicyError, match="cannot connect"):
        RemotePolicy("127.0.0.1:1", timeout=5)
    with pytest.raises(ValueError, match="--max-batch"):
        PolicyServer(_reference, CHUNK, max_batch=0)
    with pytest.raises(ValueError, match="--port"):
        PolicyServer(_reference, CHUNK, port=70000)


def test_eval_cli_checks_its_server_arguments(capsys, tmp_path):
    from cli import main as cli

    assert cli(["eval", "--ckpt", "x", "--server", "127.0.0.1:1", "--out", str(tmp_path / "a")]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli(["eval", "--policy", "server", "--out", str(tmp_path / "b")]) == 2
    assert "--server: expected a policy server's host:port" in capsys.readouterr().err
    assert cli(["eval", "--server", "127.0.0.1:1", "--suites", "spatial", "--out", str(tmp_path / "c")]) == 2
    assert "cannot connect" in capsys.readouterr().err
    assert cli(["serve", "--ckpt", str(tmp_path / "missing")]) == 2
    assert "no such directory" in capsys.readouterr().err
