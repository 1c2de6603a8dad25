"""``cogvla serve``: a policy server over websockets and msgpack, after openpi's protocol. Its
client, ``RemotePolicy``, which lets ``cogvla eval`` score a policy behind one, is eval/remote.py.

    cogvla serve --ckpt checkpoints/small-spatial [--port 8000] [--host 127.0.0.1] [--max-batch 8]

Protocol (eval/wire.py has the encoding): on connect the server sends its metadata (one msgpack
map: the policy, its chunk, the observation it takes, the limits); then each binary message is
one observation and gets one reply, in order, with the action chunk. A message that fails
validation (malformed msgpack, a missing key, a wrong shape or dtype, an instruction too long,
a message over ``max_message_bytes``) gets a text frame that says what is wrong, as openpi's
server answers errors, and the connection stays open. A message beyond four times the limit is
refused by the websocket layer itself (close code 1009); the server keeps serving.

Requests from every connection go into one queue. A batcher takes what is waiting (up to
``max_batch``), pads it to the next power of two, so that the jitted policy compiles once per
bucket and never per batch, and runs it in the event loop's thread (requests that arrive
meanwhile wait in the sockets and form the next batch). A
client that sends several observations before reading (``RemotePolicy`` does, one per
environment) is batched as concurrent clients are. Each reply carries ``server_timing``:
queue_ms, infer_ms and the batch size.
"""

from __future__ import annotations

import asyncio
import dataclasses
import statistics
import threading
import time

import numpy as np

from eval.policy import PolicyError
from eval.wire import IMAGE_KEYS, KEYS, PROMPT_KEY, STATE_DIM, STATE_KEY, ObservationSpec, WireError, packb, \
    unpackb, validate

PROTOCOL = 1
DEFAULT_PORT = 8000
DEFAULT_MAX_MESSAGE = 8 * 1024 * 1024


@dataclasses.dataclass
class _Request:
    frames: np.ndarray
    state: np.ndarray
    prompt: str
    future: asyncio.Future
    t_recv: float


def buckets(max_batch: int) -> list[int]:
    """The padded batch sizes: powers of two up to ``max_batch`` (and it)."""
    out, b = [], 1
    while b < max_batch:
        out.append(b)
        b *= 2
    return out + [max_batch]


class PolicyServer:
    """Serves ``fn(frames (B, 2, H, W, 3) uint8, state (B, 8) float32, instructions) -> (B, K, 7)``.

    ``start()`` binds and serves from a background thread (returns the port); ``stop()`` ends it.
    ``serve_forever()`` serves in the calling thread until interrupted."""

    def __init__(self, fn, chunk: int, *, metadata: dict | None = None, host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, max_batch: int = 8, max_message_bytes: int = DEFAULT_MAX_MESSAGE,
                 spec: ObservationSpec = ObservationSpec(), image_size: int | None = None):
        if not callable(fn):
            raise ValueError(f"PolicyServer: fn must be callable, got {type(fn).__name__}")
        if not (isinstance(max_batch, int) and max_batch >= 1):
            raise ValueError(f"--max-batch: expected a positive int, got {max_batch!r}")
        if not (isinstance(max_message_bytes, int) and max_message_bytes >= 1024):
            raise ValueError(f"--max-message-bytes: expected an int >= 1024, got {max_message_bytes!r}")
        if not (isinstance(port, int) and 0 <= port < 65536):
            raise ValueError(f"--port: expected 0..65535 (0: any free port), got {port!r}")
        self.fn, self.chunk, self.host, self.port = fn, int(chunk), host, port
        self.max_batch, self.max_message_bytes, self.spec = max_batch, max_message_bytes, spec
        self.buckets = buckets(max_batch)
        self.image_size = image_size
        self.metadata = {
            "server": "cogvla-serve", "protocol": PROTOCOL, "chunk": self.chunk, "action_dim": 7,
            "observation": {"keys": list(KEYS), IMAGE_KEYS[0]: "uint8 (H, W, 3), agentview, upright",
                            IMAGE_KEYS[1]: "uint8 (H, W, 3), wrist, the same shape",
                            STATE_KEY: f"float ({STATE_DIM},): eef position, eef axis-angle, 2 finger joints",
                            PROMPT_KEY: f"str, 1..{spec.max_prompt_chars} characters",
                            "image_size_range": [spec.min_image, spec.max_image],
                            "preferred_image_size": image_size},
            "reply": {"actions": f"float32 ({self.chunk}, 7): delta eef position, axis-angle, gripper (-1 open, +1 close)",
                      "server_timing": "queue_ms, infer_ms, batch"},
            "max_message_bytes": max_message_bytes, "max_batch": max_batch, **(metadata or {})}
        self._timings: list[tuple[float, float, int]] = []
        self.errors = 0
        self._loop = self._thread = None
        self.on_ready = None          # called with the bound port once serving (serve_forever's callers)
        self._started = threading.Event()

    # ------------------------------------------------------------------ inference
    def _infer(self, frames: np.ndarray, state: np.ndarray, prompts: list[str]) -> np.ndarray:
        b = len(prompts)
        size = next(s for s in self.buckets if s >= b)
        if size > b:
            pad = size - b
            frames = np.concatenate([frames, np.repeat(frames[-1:], pad, 0)])
            state = np.concatenate([state, np.repeat(state[-1:], pad, 0)])
            prompts = prompts + [prompts[-1]] * pad
        out = np.asarray(self.fn(frames, state, prompts), np.float32)
        if out.shape != (size, self.chunk, 7):
            raise PolicyError(f"the policy returned {out.shape}; expected ({size}, {self.chunk}, 7)")
        return out[:b]

    def warmup(self, image_size: int, log=None) -> None:
        """Compile every bucket at ``image_size`` before the first client."""
        for b in self.buckets:
            t0 = time.perf_counter()
            self._infer(np.zeros((b, 2, image_size, image_size, 3), np.uint8), np.zeros((b, STATE_DIM), np.float32),
                        ["warm up"] * b)
            if log:
                log(f"cogvla serve: batch {b} at {image_size}x{image_size} ready in {time.perf_counter() - t0:.1f} s")

    async def _batcher(self):
        while True:
            items = [await self._queue.get()]
            await asyncio.sleep(0)          # let the connections queue what has already arrived
            while len(items) < self.max_batch and not self._queue.empty():
                items.append(self._queue.get_nowait())
            groups: dict[tuple, list[_Request]] = {}
            for it in items:
                groups.setdefault(it.frames.shape, []).append(it)
            for group in groups.values():
                t0 = time.perf_counter()
                try:   # in the loop's thread: a hop to a worker thread cost more than a small model's step
                    acts = self._infer(np.stack([g.frames for g in group]), np.stack([g.state for g in group]),
                                       [g.prompt for g in group])
                except Exception as e:  # the policy failed: every client of the batch hears why
                    for g in group:
                        g.future.set_result(("error", f"cogvla serve: the policy failed: {type(e).__name__}: {e}"))
                    continue
                t1 = time.perf_counter()
                for g, a in zip(group, acts):
                    timing = {"queue_ms": 1e3 * (t0 - g.t_recv), "infer_ms": 1e3 * (t1 - t0), "batch": len(group)}
                    self._timings.append((timing["queue_ms"], timing["infer_ms"], len(group)))
                    g.future.set_result(("ok", {"actions": a, "server_timing": timing}))

    # ------------------------------------------------------------------ connections
    async def _handler(self, ws):
        loop = asyncio.get_running_loop()
        await ws.send(packb(self.metadata))
        order: asyncio.Queue = asyncio.Queue()
        sender = asyncio.create_task(self._sender(ws, order))
        try:
            async for msg in ws:
                fut = loop.create_future()
                try:
                    if isinstance(msg, str):
                        raise WireError("expected a binary msgpack message; got a text frame")
                    if len(msg) > self.max_message_bytes:
                        raise WireError(f"the message has {len(msg)} bytes; the limit is {self.max_message_bytes} "
                                        f"(--max-message-bytes)")
                    frames, state, prompt = validate(unpackb(msg), self.spec)
                except WireError as e:
                    self.errors += 1
                    fut.set_result(("error", f"cogvla serve: {e}"))
                else:
                    await self._queue.put(_Request(frames, state, prompt, fut, time.perf_counter()))
                await order.put(fut)
        except Exception:   # the client went away mid-message: nothing to answer
            pass
        finally:
            await order.put(None)
            await sender

    @staticmethod
    async def _sender(ws, order: asyncio.Queue):
        while (fut := await order.get()) is not None:
            kind, body = await fut
            try:
                await ws.send(body if kind == "error" else packb(body))
            except Exception:
                return

    async def _main(self):
        from websockets.asyncio.server import serve

        self._queue = asyncio.Queue()
        batcher = asyncio.create_task(self._batcher())
        # no keepalive pings from the server: inference runs in the loop's thread, and a long one
        # (a 7B model on a CPU) must not time a healthy client out
        async with serve(self._handler, self.host, self.port, compression=None, ping_interval=None,
                         max_size=4 * self.max_message_bytes) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._stop = asyncio.Event()
            self._started.set()
            if self.on_ready is not None:
                self.on_ready(self.port)
            await self._stop.wait()
        batcher.cancel()

    def start(self) -> int:
        """Serve from a background thread; returns the bound port."""
        def run():
            self._loop = asyncio.new_event_loop()
            try:
                self._loop.run_until_complete(self._main())
            except BaseException as e:  # a bind error: start() reports it
                self._error = e
                self._started.set()
        self._error = None
        self._thread = threading.Thread(target=run, name="cogvla-serve", daemon=True)
        self._thread.start()
        self._started.wait(60)
        if self._error is not None:
            raise OSError(f"cogvla serve: cannot serve on {self.host}:{self.port}: {self._error}")
        return self.port

    def stop(self) -> None:
        if self._loop is not None and self._thread is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(30)

    def serve_forever(self) -> None:
        try:
            asyncio.run(self._main())
        except KeyboardInterrupt:
            pass

    def stats(self) -> dict:
        """Median and p90 queue and inference times over every reply so far."""
        if not self._timings:
            return {"replies": 0, "errors": self.errors}
        q, i, b = (list(x) for x in zip(*self._timings))
        pct = lambda xs, p: sorted(xs)[min(len(xs) - 1, int(p * len(xs)))]   # noqa: E731
        return {"replies": len(q), "errors": self.errors, "queue_ms_median": statistics.median(q),
                "infer_ms_median": statistics.median(i), "infer_ms_p90": pct(i, 0.9), "batch_mean": statistics.mean(b)}


def checkpoint_server(ckpt: str, *, dataset: str | None = None, **kw) -> PolicyServer:
    """A server for a CogVLA checkpoint (a training run or a parameter checkpoint)."""
    from eval.evaluate import EvalConfig, resolution_for
    from eval.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_dir(ckpt, dataset=dataset)
    if policy.state_policy:
        raise PolicyError(f"--ckpt {ckpt}: a state policy reads the simulator's privileged state, which a client "
                          f"cannot send; serve a camera policy")
    size = resolution_for(EvalConfig(policy="ckpt", ckpt=ckpt), policy.loaded)
    return PolicyServer(lambda f, s, i: policy(f, s, i), policy.chunk,
                        metadata={"policy": policy.describe()}, image_size=size, **kw)
