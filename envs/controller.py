"""7-D delta-EEF actions -> Panda joint position targets (differential IK), in JAX.

An action is [dpos(3), daxis-angle(3), gripper] in [-1, 1], scaled like robosuite's OSC_POSE:
0.05 m and 0.5 rad per unit; gripper -1 opens and +1 closes. The position delta is in the
world frame and the rotation delta is applied in the world frame (R_goal = R(dw) R_eef).

Each control step solves one damped least-squares step dq = J^T (J J^T + l^2 I)^-1 [dp; dw],
with a null-space pull toward the home posture, and adds it to the previous joint command, so
the position servos integrate away gravity sag. The command stays within MAX_LEAD rad of the
measured joints and inside the joint limits. The Jacobian is built from the joint anchors and
axes (d.xanchor, d.xaxis), which MJX-JAX, MJX-Warp and C MuJoCo all provide.
"""

from __future__ import annotations

import jax.numpy as jnp

POS_SCALE = 0.05
ROT_SCALE = 0.5
DAMPING = 0.05
NULLSPACE_GAIN = 0.05
MAX_LEAD = 0.25
FINGER_OPEN, FINGER_CLOSED = 0.04, -0.005


def jacobian(xanchor, xaxis, point):
    """(6, n) geometric Jacobian of `point` for n hinge joints with world anchors/axes (n, 3)."""
    jacp = jnp.cross(xaxis, point[None, :] - xanchor)      # (n, 3)
    return jnp.concatenate([jacp.T, xaxis.T], axis=0)


def clip_action(action):
    return jnp.clip(action, -1.0, 1.0)


def arm_command(action, q, q_cmd_prev, q_home, xanchor, xaxis, eef_pos, lo, hi):
    """New (7,) joint command from one action. All inputs are for one environment."""
    a = clip_action(action)
    err = jnp.concatenate([POS_SCALE * a[:3], ROT_SCALE * a[3:6]])
    J = jacobian(xanchor, xaxis, eef_pos)
    JJt = J @ J.T + (DAMPING ** 2) * jnp.eye(6, dtype=J.dtype)
    J_pinv = J.T @ jnp.linalg.solve(JJt, jnp.eye(6, dtype=J.dtype))
    dq = J_pinv @ err
    null = jnp.eye(J.shape[1], dtype=J.dtype) - J_pinv @ J
    dq = dq + null @ (NULLSPACE_GAIN * (q_home - q))
    q_cmd = q_cmd_prev + dq
    q_cmd = jnp.clip(q_cmd, q - MAX_LEAD, q + MAX_LEAD)
    return jnp.clip(q_cmd, lo, hi)


def finger_command(gripper):
    """Per-finger joint target from the gripper action (-1 open .. +1 closed)."""
    g = (jnp.clip(gripper, -1.0, 1.0) + 1.0) / 2.0
    return FINGER_OPEN * (1.0 - g) + FINGER_CLOSED * g


def gripper_for_finger(finger: float) -> float:
    """The gripper action whose per-finger target is ``finger``: ``finger_command``'s inverse."""
    g = (FINGER_OPEN - finger) / (FINGER_OPEN - FINGER_CLOSED)
    return float(min(max(2.0 * g - 1.0, -1.0), 1.0))
