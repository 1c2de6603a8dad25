"""Batch rendering of the agentview and wrist cameras, upright uint8 (B, 2, H, W, 3).

* ``warp``: MJX-Warp's batch ray-tracer (``mjx.create_render_context`` / ``refit_bvh`` /
  ``render`` / ``get_rgb``). On NVIDIA GPUs it renders the physics data directly; on CPU (and
  whenever physics is not MJX-Warp) a Warp copy of the model receives qpos and mocap poses and
  runs forward kinematics before rendering.
* ``mujoco``: MuJoCo's C renderer (``mujoco.Renderer``) over the batch on the host, through
  EGL (``MUJOCO_GL=egl``). Same cameras, same intrinsics (fovy) and extrinsics.

Both render geom groups 0-2 (group 3 holds hidden collision geometry).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from envs.scene import CAMERAS

GEOM_GROUPS = (0, 1, 2)


def make_renderer(env, batch: int):
    if env.render_backend == "warp":
        return _warp_renderer(env, batch)
    return _mujoco_renderer(env, batch)


def _warp_renderer(env, batch: int):
    m = env.model
    res = env.cfg.resolution
    cam_ids = [m.camera(c).id for c in CAMERAS]
    active = [i in cam_ids for i in range(m.ncam)]
    rc = mjx.create_render_context(mjm=m, nworld=batch, cam_res=(res, res), render_rgb=True, render_depth=False,
                                   enabled_geom_groups=list(GEOM_GROUPS), cam_active=active,
                                   use_shadows=False)
    rcp = rc.pytree()
    same = env.physics == "warp"
    mxw = env.mx if same else mjx.put_model(m, impl="warp")
    order = sorted(range(len(cam_ids)), key=lambda k: cam_ids[k])  # context numbers active cameras by id

    def to_u8(x):
        return jnp.clip(jnp.round(x * 255.0), 0, 255).astype(jnp.uint8) if jnp.issubdtype(x.dtype, jnp.floating) \
            else x.astype(jnp.uint8)

    def frames(dw):
        dw = mjx.refit_bvh(mxw, dw, rcp)
        rgb, _, _ = mjx.render(mxw, dw, rcp)
        imgs = [jax.vmap(mjx.get_rgb, in_axes=(None, None, 0))(rcp, order.index(k), rgb) for k in range(len(CAMERAS))]
        return jnp.stack([to_u8(i[..., :3]) for i in imgs], axis=1)

    # The context owns Warp buffers that are freed with it: the returned closure keeps it alive.
    if same:
        fn = jax.jit(frames)
        return lambda d, _rc=rc: fn(d)

    blank = jax.jit(jax.vmap(lambda _: mjx.make_data(m, impl="warp", naconmax=batch * 8, njmax=64)))(jnp.arange(batch))

    @jax.jit
    def from_jax(d):
        dw = blank.replace(qpos=d.qpos, mocap_pos=d.mocap_pos, mocap_quat=d.mocap_quat)
        dw = jax.vmap(mjx.forward, in_axes=(None, 0))(mxw, dw)
        return frames(dw)

    return lambda d, _rc=rc: from_jax(d)


def _mujoco_renderer(env, batch: int):
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    m, res = env.model, env.cfg.resolution
    renderer = mujoco.Renderer(m, height=res, width=res)
    opt = mujoco.MjvOption()
    for g in range(6):
        opt.geomgroup[g] = 1 if g in GEOM_GROUPS else 0
    d = mujoco.MjData(m)

    def render(data):
        qpos, mpos, mquat = (np.asarray(x) for x in (data.qpos, data.mocap_pos, data.mocap_quat))
        out = np.zeros((qpos.shape[0], len(CAMERAS), res, res, 3), np.uint8)
        for b in range(qpos.shape[0]):
            d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = qpos[b], mpos[b], mquat[b]
            mujoco.mj_forward(m, d)
            for c, cam in enumerate(CAMERAS):
                renderer.update_scene(d, camera=cam, scene_option=opt)
                out[b, c] = renderer.render()
        return jnp.asarray(out)

    return render
