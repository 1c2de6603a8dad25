"""One LIBERO task in MJX-Warp, batched: reset, step, proprio, success, render (issue 24).

``LiberoMjxEnv(scene)`` wraps ``MjxStepper`` with the episode's bookkeeping in a ``State`` (a
``flax.struct`` dataclass, like envs/env.py's) and LIBERO's observation of the robot:
``proprio`` is OpenVLA-OFT's 8-D LIBERO state (eval/libero.py ``proprio``): robosuite's
``robot0_eef_pos`` (the grip site), ``robot0_eef_quat`` (the hand body's orientation) as axis-angle,
and ``robot0_gripper_qpos`` (the two finger joints), as robosuite's observables sample them: in the
update after substep 23 of 25 (``scene.observed_substep``, from the sampling clock LIBERO's
``set_init_state`` leaves), so an observation lags the step's end by 1-2 substeps (measured: equal
to the sim after the 24th ``mj_step`` in 300 of 300 steps). ``render`` shows the cameras at the
same sample (envs/libero/render.py's ``WarpRenderer`` at ``seen.kin_qpos``), in eval/libero.py's
orientation; ``success`` is LIBERO's ``_check_success`` (envs/libero/goals.py) on the data the step
left, as LIBERO checks it after ``env.step``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.libero import goals
from envs.libero.mjx_stepper import Control, MjxStepper, Seen
from envs.libero.scene import TaskScene


@struct.dataclass
class State:
    data: object              # batched mjx.Data (Warp)
    control: Control          # robosuite's controller and gripper memory
    init_id: jax.Array        # (B,) LIBERO init state index
    t: jax.Array              # (B,) policy steps taken
    overflow: jax.Array       # (B,) Warp's contact or constraint buffers overflowed (sticky)
    seen: Seen                # what robosuite's observables sampled in the last step


def quat_to_axisangle(quat_wxyz):
    """MuJoCo's (w, x, y, z) quaternion -> axis-angle, as OpenVLA-OFT's ``quat2axisangle`` computes it
    from robosuite's (x, y, z, w): w clipped to [-1, 1], zero where sqrt(1 - w^2) is exactly 0."""
    w = jnp.clip(quat_wxyz[..., 0], -1.0, 1.0)
    xyz = quat_wxyz[..., 1:]
    den = jnp.sqrt(1.0 - w * w)
    safe = jnp.where(den == 0.0, 1.0, den)
    return jnp.where((den == 0.0)[..., None], 0.0, xyz * (2.0 * jnp.arccos(w) / safe)[..., None])


class LiberoMjxEnv:
    """A LIBERO task's episodes in MJX-Warp. All methods are batched over B episodes."""

    def __init__(self, scene: TaskScene, *, resolution: int = 128, **stepper_kw):
        self.scene = scene
        self.stepper = MjxStepper(scene, **stepper_kw)
        self.model = self.stepper.model
        scene.goal.check_model(self.model)
        self.resolution = int(resolution)
        self._fingers = np.array(scene.gripper.qpos_adr)
        self._proprio = jax.jit(self._proprio_impl)
        self._success = jax.jit(lambda d: goals.success(scene.goal, d))
        self._renderers: dict[int, object] = {}

    def reset(self, init_ids) -> State:
        """Episodes at LIBERO's init states ``init_ids`` (B,)."""
        d, c, seen = self.stepper.reset(init_ids)
        B = int(np.asarray(init_ids).size)
        return State(data=d, control=c, init_id=jnp.asarray(init_ids, jnp.int32), t=jnp.zeros((B,), jnp.int32),
                     overflow=jnp.zeros((B,), bool), seen=seen)

    def step(self, state: State, actions) -> State:
        """One policy step of (B, 7) actions (robosuite's env.step: 6 OSC_POSE deltas, the gripper)."""
        d, c, overflow, seen = self.stepper.step(state.data, state.control, actions)
        return state.replace(data=d, control=c, t=state.t + 1, overflow=overflow, seen=seen)

    def check(self, state: State) -> None:
        """Raise if any episode overflowed Warp's buffers (its contacts would be missing)."""
        self.stepper.check(state.overflow)

    def proprio(self, state: State) -> jax.Array:
        """(B, 8) float32: eef position, eef axis-angle, the two finger joints: LIBERO's state as its
        observation after the step holds it (sampled at ``scene.observed_substep``, not the step's end)."""
        return self._proprio(state.seen)

    def _proprio_impl(self, seen: Seen):
        return jnp.concatenate([seen.eef_pos, quat_to_axisangle(seen.hand_quat), seen.qpos[:, self._fingers]],
                               axis=-1).astype(jnp.float32)

    def success(self, state: State) -> jax.Array:
        """(B,) bool: LIBERO's ``_check_success()`` on each episode's data."""
        return self._success(state.data)

    def render(self, state: State) -> jax.Array:
        """(B, 2, H, W, 3) uint8 agentview and wrist frames as LIBERO's observation after the step holds
        them (at ``scene.observed_substep``), in the orientation eval/libero.py hands a policy."""
        from envs.libero.render import WarpRenderer

        B = int(state.t.shape[0])
        if B not in self._renderers:
            self._renderers[B] = WarpRenderer(self.scene, B, self.resolution, model=self.model, mx=self.stepper.mx)
        return self._renderers[B](state.data, qpos=state.seen.kin_qpos)
