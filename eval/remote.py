"""``RemotePolicy``: the client of a ``cogvla serve`` policy server (eval/serve.py; or any server of
openpi's protocol, eval/wire.py), through which ``cogvla eval --server`` and ``cogvla eval --sim
libero --server`` score a policy. Apart from the server, since the evaluation loop imports the
client and the server imports the evaluation's render size (``checkpoint_server``)."""

from __future__ import annotations

import numpy as np

from eval.policy import Policy, PolicyError, PolicyInput
from eval.wire import IMAGE_KEYS, PROMPT_KEY, STATE_KEY, packb, unpackb


class RemotePolicy(Policy):
    """A policy behind a ``cogvla serve`` (or any server of the same protocol): every environment's
    observation is sent before any reply is read, so that the server batches them."""

    needs_frames = True

    def __init__(self, uri: str, timeout: float = 600.0):
        from websockets.sync.client import connect

        if not uri.startswith(("ws://", "wss://")):
            uri = f"ws://{uri}"
        try:
            self._ws = connect(uri, compression=None, max_size=None, open_timeout=timeout, legacy=True)
        except (OSError, TimeoutError) as e:
            raise PolicyError(f"--server {uri}: cannot connect ({e})") from None
        self.timeout = timeout
        self.metadata = unpackb(self._ws.recv(timeout=timeout))
        if not isinstance(self.metadata, dict) or "chunk" not in self.metadata:
            raise PolicyError(f"--server {uri}: its first message is not a policy server's metadata")
        self.chunk = int(self.metadata["chunk"])
        self.last_timing = None     # the last reply's server_timing
        self.uri = uri
        self.name = f"remote {self.metadata.get('policy', {}).get('name', 'policy')} ({uri})"

    def describe(self) -> dict:
        return {"name": self.name, "chunk": self.chunk, "server": self.uri, "server_metadata": self.metadata}

    def act(self, inp: PolicyInput):
        import jax.numpy as jnp

        frames, state = np.asarray(inp.frames), np.asarray(inp.state, np.float32)
        for b in range(frames.shape[0]):
            self._ws.send(packb({IMAGE_KEYS[0]: frames[b, 0], IMAGE_KEYS[1]: frames[b, 1], STATE_KEY: state[b],
                                 PROMPT_KEY: inp.instructions[b]}))
        out = []
        for _ in range(frames.shape[0]):
            r = self._ws.recv(timeout=self.timeout)
            if isinstance(r, str):
                raise PolicyError(f"--server {self.uri}: {r}")
            reply = unpackb(r)
            self.last_timing = reply.get("server_timing")
            out.append(np.asarray(reply["actions"], np.float32))
        return jnp.asarray(np.stack(out))

    def close(self) -> None:
        self._ws.close()
