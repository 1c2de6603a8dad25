"""Training logs: JSONL and TensorBoard writers, the console progress bar, and the MFU estimate.

MFU = model FLOPs per second / the device's peak. Model FLOPs per sample come from the analytic
count (``cogvla_jax/flops.py``): forward x 3 for full fine-tuning; for LoRA, the frozen weights need
no weight gradients, so forward x 2 plus one more forward's worth for the fully trained modules
(LoRA's own factors, under 2% at r=32, are left out). Rematerialisation's recomputation is not
counted (it is hardware work, not model work). Peaks are dense tensor-core numbers; a device not
in the table gets no MFU.
"""

from __future__ import annotations

import json
import os
import sys
import time

from cogvla_jax.config import CogVLAConfig
from cogvla_jax.flops import breakdown

# dense peak FLOP/s: (bf16, fp32 via TF32 tensor cores)
PEAKS = {
    "H200": (989e12, 494e12),
    "H100 PCIe": (756e12, 378e12),
    "H100": (989e12, 494e12),
    "A100": (312e12, 156e12),
    "L4": (121e12, 60e12),
    "TPU v4": (275e12, None),
    "TPU v5 lite": (197e12, None),
    "TPU v5p": (459e12, None),
}
TRAINED_COMPONENTS = ("projectors", "gate", "lfp_routers", "proprio_projector", "action_head")


def peak_flops(device_kind: str, bf16: bool) -> float | None:
    for name, (p16, p32) in PEAKS.items():
        if name in device_kind:
            return p16 if bf16 else p32
    return None


def train_flops_per_sample(cfg: CogVLAConfig, mode: str) -> float:
    from cogvla_jax import models, statemlp

    if models.is_state_policy(cfg):
        return 3.0 * statemlp.flops_per_sample(cfg)
    parts = breakdown(cfg)
    fwd = sum(parts.values())
    if mode == "full":
        return 3.0 * fwd
    return 2.0 * fwd + sum(parts.get(k, 0.0) for k in TRAINED_COMPONENTS)


class Writer:
    """metrics.jsonl (one object per logged step) and, when available, TensorBoard scalars.

    On resume from step S, lines past S (logged after the last checkpoint by the run that stopped)
    are dropped and TensorBoard purges its events past S, so the curves have no doubled steps."""

    def __init__(self, run_dir: str, resume_step: int = 0, tensorboard: bool = True):
        self.path = os.path.join(run_dir, "metrics.jsonl")
        if resume_step and os.path.exists(self.path):
            keep = []
            with open(self.path) as f:
                for line in f:
                    try:
                        if json.loads(line)["step"] <= resume_step:
                            keep.append(line)
                    except (json.JSONDecodeError, KeyError):
                        break                       # a line cut short by the kill
            tmp = self.path + ".tmp"
            with open(tmp, "w") as f:
                f.writelines(keep)
            os.replace(tmp, self.path)
        elif not resume_step and os.path.exists(self.path):
            os.unlink(self.path)
        self.f = open(self.path, "a")
        self.tb = None
        self.tb_note = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                self.tb_note = "TensorBoard logs are off: tensorboardX is not installed (pip install tensorboardX)"
            else:
                kw = {"purge_step": resume_step + 1} if resume_step else {}
                self.tb = SummaryWriter(os.path.join(run_dir, "tb"), **kw)

    def write(self, step: int, scalars: dict) -> None:
        self.f.write(json.dumps({"step": step, **scalars}) + "\n")
        self.f.flush()
        if self.tb is not None:
            for k, v in scalars.items():
                if isinstance(v, list):
                    for i, x in enumerate(v):
                        self.tb.add_scalar(f"{k}/{i}", x, step)
                elif isinstance(v, (int, float)):
                    self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        self.f.close()
        if self.tb is not None:
            self.tb.close()


class Progress:
    """A progress bar on stderr (tqdm): the trainer's over its steps, with the latest loss and
    throughput; ``cogvla eval``'s over its episodes."""

    def __init__(self, total: int, start: int, enabled: bool = True, desc: str = "train", unit: str = "step"):
        self.bar = None
        self.t0 = time.perf_counter()
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=start, desc=desc, unit=unit, file=sys.stderr,
                            dynamic_ncols=True, mininterval=0.5)

    def update(self, n: int, **postfix) -> None:
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in postfix.items()},
                                     refresh=False)

    def set_total(self, total: int) -> None:
        if self.bar is not None:
            self.bar.total = total
            self.bar.refresh()

    def write(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
