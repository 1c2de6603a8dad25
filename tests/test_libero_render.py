"""LIBERO's cameras in MJX-Warp (envs/libero/render.py): on a small textured scene without LIBERO, the
model edits Warp is given, the frames' orientation and Warp against C MuJoCo; then, with real LIBERO
(spatial task 0, built once for the module), the cameras and the C-MuJoCo reference against LIBERO's
own OffScreenRenderEnv observation, Warp against the reference at two init states and after three
MjxStepper steps, and bad input. The LIBERO part is skipped, saying how to install it, without the
optional extra ``libero``; the file takes ~55 s on 2 CPU cores with Warp's kernel cache warm (its
first run compiles Warp's kernels: ~30-50 s more).

Measured (2-core x86-64 CPU, Warp's CPU device, 128 px, mean absolute difference in 0-255 levels,
agentview / wrist): the reference at init state 0 equals LIBERO's observation bit for bit (0.0, and
below 0.01 from MJX's float32 poses); Warp against the reference 4.28 / 4.84 at init state 0, 4.28 /
5.21 at init state 7, after the three steps 4.25 / 5.15 and 4.29 / 5.50 (at the qpos robosuite's
cameras sample, 4.25 / 5.15 and 4.27 / 5.49); Warp after the steps against the reference before
them 25.5 on the wrist (the arm and its camera moved). The small scene: 4.46 / 4.54 (its
alpha-0.2 box is blended by OpenGL, hidden in Warp; Gouraud against per-pixel spot lighting); 58 /
68 without the sRGB linearization, and unmirrored frames fail the orientation checks.
"""

from __future__ import annotations

import os
import types

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from envs.libero import render  # noqa: E402
from eval import libero as lib  # noqa: E402

MISSING = lib.missing_libero()
AGENT_MAE, WRIST_MAE = 5.5, 6.5          # measured at most 4.29 / 5.50 (module docstring)
SMALL_MAE = 6.0                          # measured 4.46 / 4.54 (agentview / wrist)


def _mae(a, b) -> float:
    return float(np.abs(np.asarray(a, np.int32) - np.asarray(b, np.int32)).mean())


# ---------------------------------------------------------------------- without LIBERO

SMALL = """
<mujoco>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.75 0.7 0.65" rgb2="0.5 0.55 0.6"
             colorspace="sRGB"/>
    <material name="floor" texture="grid" texrepeat="2 2" specular="0.3" shininess="0"/>
    <material name="glass" rgba="0.5 0.8 1 0.2"/>
    <material name="tinted" rgba="0.2 0.9 0.2 0.7"/>
  </asset>
  <worldbody>                              <!-- robosuite draws groups 1 and 2 -->
    <light pos="0 0 3" dir="0 0 -1" diffuse="0.7 0.7 0.7" specular="0.3 0.3 0.3"/>
    <geom group="1" name="floor" type="plane" size="1 1 0.1" material="floor"/>
    <geom group="1" name="red" type="box" pos="-0.3 0 0.1" size="0.1 0.1 0.1" rgba="1 0 0 1"/>
    <geom group="1" name="glass" type="box" pos="0.3 0.3 0.1" size="0.06 0.06 0.06" material="glass"/>
    <geom group="1" name="tinted" type="box" pos="0.3 -0.3 0.1" size="0.06 0.06 0.06" material="tinted"/>
    <geom name="hull" type="box" pos="0 0.5 0.1" size="0.05 0.05 0.05" rgba="0 0 1 1" group="3"/>
    <camera name="agentview" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <body name="hand" pos="0 -0.4 1.2">
      <freejoint/>
      <geom type="sphere" size="0.01" group="3"/>
      <camera name="robot0_eye_in_hand" pos="0 0 0" xyaxes="1 0 0 0 1 0" fovy="75"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def small():
    import mujoco

    return mujoco.MjModel.from_xml_string(SMALL)


def test_warp_edits_on_a_small_scene(small):
    m = small
    before = m.tex_data.copy()
    e = render.warp_edits(m, texture_texels=128)
    assert np.array_equal(m.tex_data, before)                                   # the caller's model is untouched
    floor = m.material("floor").id
    assert e.shininess_fixed == ["floor"] and e.mat_shininess[floor] == render.SHININESS_ZERO
    tex = render._texture_pixels(m, m.texture("grid").id)
    assert e.srgb_linearized == ["grid"]                            # OpenGL samples it as sRGB: 191 -> 133, ...
    lin = np.round(255 * ((tex / 255 + 0.055) / 1.055) ** 2.4)                   # (no texel below 0.04045 here)
    filtered = render._texture_pixels(e.model, m.texture("grid").id).astype(float)
    assert abs(filtered.mean() - lin.mean()) < 0.5 and filtered.std() < lin.std()
    assert e.textures_filtered == {"grid": 2}                                   # 512 -> 128 texels a side
    assert e.specular_scaled["floor"] == pytest.approx(filtered[..., :3].mean() / 255, abs=1e-4)
    assert e.mat_specular[floor] == pytest.approx(0.3 * filtered[..., :3].mean() / 255, rel=1e-4)
    assert e.hidden == ["glass"] and e.opaque == ["tinted"]                      # alpha 0.2 hidden, 0.7 drawn opaque
    assert e.geom_rgba[m.geom("glass").id].tolist() == [0, 0, 0, 0]
    assert e.reflective == [] and e.visible_sites == 0
    plain = render.warp_edits(m, texture_texels=None)
    assert plain.textures_filtered == {}
    assert np.array_equal(render._texture_pixels(plain.model, 0), lin.astype(np.uint8))
    with pytest.raises(render.RenderError, match="texture_texels: expected a positive int or None"):
        render.warp_edits(m, texture_texels=0)
    with pytest.raises(render.RenderError, match=r"hide_alpha: expected a number in \[0, 1\]"):
        render.warp_edits(m, hide_alpha=2)


def test_warp_and_reference_agree_on_a_small_scene_in_the_policy_orientation(small):
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    m = small
    mx = mjx.put_model(m, impl="warp")
    qpos = np.tile(m.qpos0, (2, 1)).astype(np.float32)
    qpos[1, :3] += [0.3, 0.2, 0.0]                             # the second world's hand camera moved
    blank = jax.vmap(lambda _: mjx.make_data(m, impl="warp", naconmax=16, njmax=64))(jnp.arange(2))
    d = jax.jit(jax.vmap(mjx.forward, (None, 0)))(mx, blank.replace(qpos=jnp.asarray(qpos)))
    w = np.asarray(render.WarpRenderer(m, 2, 64, mx=mx)(d))      # the renderer dropped as soon as it returns
    with render.ReferenceRenderer(m, 64) as rr:
        r = rr(d)
        with pytest.raises(render.RenderError, match=r"qpos, qvel: expected finite arrays of shapes \(7,\) and \(6,\)"):
            rr.render_state(np.zeros(3))
    assert w.shape == r.shape == (2, 2, 64, 64, 3) and w.dtype == r.dtype == np.uint8
    print(f"\nsmall scene, Warp against C MuJoCo: {[round(_mae(w[:, k], r[:, k]), 2) for k in range(2)]}, "
          f"wrist world 0 against world 1: {_mae(w[0, 1], w[1, 1]):.1f}")
    for k in range(2):
        assert _mae(w[:, k], r[:, k]) < SMALL_MAE
    assert _mae(w[0, 1], w[1, 1]) > 3 * SMALL_MAE                   # each world rendered from its own data
    for frames in (w, r):                                           # agentview: the red box is at world x < 0,
        a = frames[0, 0].astype(np.int32)                            # left in the upright image
        red = (a[..., 0] > 150) & (a[..., 0] > a[..., 1] + 80)
        assert red.sum() > 25                                        # measured 42 (Warp), 36 (C)
        assert np.nonzero(red)[1].mean() > 32                        # right in the policy's (mirrored) frames
        assert not ((frames[..., 2] > 200) & (frames[..., 0] < 60)).any()  # group 3 (the blue hull) not drawn
    wr = render.WarpRenderer(m, 2, 64, mx=mx)
    with pytest.raises(render.RenderError, match=r"data: expected MJX-Warp data \(impl='warp'\)"):
        wr(jax.vmap(lambda _: mjx.make_data(m, impl="jax"))(jnp.arange(2)))
    with pytest.raises(render.RenderError, match=r"data: expected batched MJX data, qpos of shape \(B, nq\)"):
        wr(mjx.make_data(m, impl="warp", naconmax=16, njmax=64))


# ---------------------------------------------------------------------- with LIBERO

ACTION = np.array([0.6, 0.4, -0.5, 0.0, 0.0, 0.2, 1.0], np.float32)


@pytest.fixture(scope="module")
def spatial(tmp_path_factory):
    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    import jax.numpy as jnp

    from envs.libero import scene
    from envs.libero.mjx_stepper import MjxStepper

    env = render.build_offscreen_env("spatial", 0, 128)
    try:
        ts = scene.export_task("spatial", 0, tmp_path_factory.mktemp("scenes"), env=env)
        obs = render.libero_observation(env, ts, 0)
        live = env.sim.model._model
        cams = render.camera_differences(live, ts.model())
        st = MjxStepper(ts)
        wr = render.WarpRenderer(ts, 2, 128, model=st.model, mx=st.mx)
        rr = render.ReferenceRenderer(ts, 128)
        d, c, _ = st.reset(np.array([0, 7]))
        init = dict(warp=np.asarray(wr(d)), ref=rr(d))
        state = rr.render_state(*ts.init_state(0))
        with render.ReferenceRenderer(ts, 64) as other:            # made, used and freed in between
            other.render_state(*ts.init_state(0))
        again = render.libero_observation(env, ts, 0)              # LIBERO still renders after ours did
        for _ in range(3):
            d, c, overflow, seen = st.step(d, c, jnp.asarray(np.stack([ACTION] * 2)))
            st.check(overflow)
        q = np.asarray(seen.kin_qpos)            # the qpos robosuite's cameras sampled in the last step
        after = dict(warp=np.asarray(wr(d)), ref=rr(d))
        at_q = dict(warp=np.asarray(wr(d, qpos=q)), ref=rr(d, qpos=q))
        yield types.SimpleNamespace(env=env, live=live, ts=ts, st=st, wr=wr, rr=rr, d=d, obs=obs, again=again,
                                    cams=cams, init=init, after=after, at_q=at_q, q=q, state=state)
        rr.close()
    finally:
        env.close()


def test_cameras_and_reference_are_libero_s(spatial):
    s = spatial
    assert tuple(f"{c}_image" for c in render.CAMERAS) == lib.CAMERAS          # eval/libero.py's cameras
    assert s.cams == {}                                                       # pose, fovy, mode, body: equal
    p = render.camera_params(s.ts.model())
    assert p["agentview"]["cam_fovy"] == 45 and p["robot0_eye_in_hand"]["cam_fovy"] == 75
    assert s.obs.shape == (2, 128, 128, 3) and s.obs.dtype == np.uint8
    m = s.ts.model()
    assert (m.vis.quality.offsamples, s.live.vis.quality.offsamples) == (4, 4)
    # robosuite's renderer, reproduced: identical frames (measured 0.0), from MJX's float32 poses ~0.003
    assert max(_mae(s.state[k], s.obs[k]) for k in range(2)) < 0.05
    assert max(_mae(s.init["ref"][0, k], s.obs[k]) for k in range(2)) < 0.05
    assert _mae(s.again, s.obs) == 0.0
    # the orientation matters: the upright (unmirrored) reference is far from what LIBERO gives
    assert min(_mae(render.to_policy(s.state)[k], s.obs[k]) for k in range(2)) > 20


def test_warp_matches_the_reference_at_init_states_and_after_steps(spatial):
    s = spatial
    for when in ("init", "after", "at_q"):
        w, r = getattr(s, when)["warp"], getattr(s, when)["ref"]
        assert w.shape == r.shape == (2, 2, 128, 128, 3) and w.dtype == r.dtype == np.uint8
        maes = [[round(_mae(w[b, k], r[b, k]), 2) for k in range(2)] for b in range(2)]
        print(f"\n{when}: Warp against C MuJoCo, [agentview, wrist] per world: {maes}")
        for b in range(2):
            assert maes[b][0] < AGENT_MAE and maes[b][1] < WRIST_MAE
    # the comparison sees motion: the steps moved the wrist camera far more than Warp differs
    moved = _mae(s.after["warp"][:, 1], s.init["ref"][:, 1])
    print(f"Warp after the steps against C MuJoCo before them, wrist: {moved:.2f}")
    assert moved > 2 * WRIST_MAE, moved
    # and the two worlds (init states 0 and 7) are rendered apart
    assert _mae(s.init["warp"][0, 1], s.init["ref"][1, 1]) > _mae(s.init["warp"][0, 1], s.init["ref"][0, 1]) + 3


def test_bad_input_is_refused(spatial):
    import mujoco
    from mujoco import mjx

    s = spatial
    m = s.st.model
    with pytest.raises(render.RenderError, match="batch: expected a positive int"):
        render.WarpRenderer(s.ts, 0, model=m)
    with pytest.raises(render.RenderError, match="resolution: expected an int render size in 32..1024"):
        render.WarpRenderer(s.ts, 2, 16, model=m)
    with pytest.raises(render.RenderError, match="resolution: expected an int render size"):
        render.ReferenceRenderer(s.ts, 128.0, model=m)
    with pytest.raises(render.RenderError, match=r"cameras: expected names of the model's cameras .* got \['nope'\]"):
        render.WarpRenderer(s.ts, 2, model=m, cameras=("agentview", "nope"))
    with pytest.raises(render.RenderError, match="scene: expected an exported TaskScene"):
        render.WarpRenderer("libero_spatial", 2)
    with pytest.raises(render.RenderError, match="samples_per_pixel: expected an int in 1..8"):
        render.WarpRenderer(s.ts, 2, model=m, samples_per_pixel=0)
    with pytest.raises(render.RenderError, match=r"mx: expected the MJX-Warp model"):
        render.WarpRenderer(s.ts, 2, model=m, mx=np.zeros(3))
    with pytest.raises(render.RenderError, match=rf"qpos: expected a float array of shape \(2, {m.nq}\)"):
        s.wr(s.d, qpos=s.q[:1])
    with pytest.raises(render.RenderError, match=rf"qpos: expected a float array of shape \(2, {m.nq}\)"):
        s.rr(s.d, qpos=s.q.astype(int))
    one, _, _ = s.st.reset(np.array([3]))
    with pytest.raises(render.RenderError, match=r"data: expected 2 worlds \(this renderer's batch\), got 1"):
        s.wr(one)
    with pytest.raises(render.RenderError, match=r"data: expected batched MJX data \(mujoco.mjx.Data"):
        s.wr(np.zeros((2, m.nq)))
    import mujoco

    import jax
    import jax.numpy as jnp

    other = mujoco.MjModel.from_xml_string(SMALL)
    wrong = jax.vmap(lambda _: mjx.make_data(other, impl="warp", naconmax=4, njmax=8))(jnp.arange(1))
    with pytest.raises(render.RenderError, match=rf"data: expected data of this model \(qpos \(B, {m.nq}\)"):
        s.rr(wrong)
