"""LIBERO's two cameras rendered from MJX-Warp data with Warp's ray tracer, and the same frames from C
MuJoCo's OpenGL renderer as a reference (issue 24).

``WarpRenderer(scene, batch, resolution)`` renders a batch of MJX-Warp data (``MjxStepper.reset`` /
``step``) into (B, 2, H, W, 3) uint8 frames of LIBERO's ``agentview`` and ``robot0_eye_in_hand``
cameras, in one jitted call (``mjx.refit_bvh`` + ``mjx.render``, the approach of envs/render.py).
``ReferenceRenderer(scene, resolution)`` renders the same data with ``mujoco.Renderer`` on the
exported model, set up as robosuite's offscreen renderer is (``MjRenderContext``): default
``MjvOption`` with geom group 0 (collision) off, ``MjvScene(maxgeom=1000)``, the model's visual
settings (4x MSAA from ``vis.quality.offsamples``, headlight, znear/zfar), the fixed camera by id. Its
frames are LIBERO's: at init state 0 of task 0 of all four suites, at 128 and 256 px, they equal
OffScreenRenderEnv's observation (``libero_observation``) bit for bit (tests/test_libero_render.py,
bench/libero_frames.py).

Both render the data's poses as they stand (``geom_xpos``, ``cam_xpos``, ...; after
``MjxStepper.reset`` those of the init state, which is what ``set_init_state`` renders), with no
forward pass; given ``qpos`` (B, nq), the kinematics at that qpos after a forward pass instead.
robosuite samples its cameras inside a step, in the update after one substep's ``mj_step``
(``scene.observed_substep``), so a step's frames show the qpos at that substep's start, not the
data after the step's last substep: pass that qpos (``MjxStepper.step``'s ``seen.kin_qpos``) for
LIBERO's frames after a step.

Cameras: pose, ``fovy`` (45 deg agentview, 75 deg wrist), mode and body come from the exported
model; ``camera_differences`` compares them with a live env's (the test checks OffScreenRenderEnv's:
equal). Orientation: what eval/libero.py hands a policy, robosuite's OpenGL-convention observation
rotated 180 degrees (``obs[::-1, ::-1]``), which is the upright image mirrored left-right
(``upright[:, ::-1]``). Both renderers return that.

What MJX-Warp's renderer (MuJoCo 3.17's mujoco_warp ``render.py``) supports, read from its source:
geoms of the enabled groups (primitives, meshes with BVHs, height fields, flex), 2D textures with
MuJoCo's texture mapping per geom type (mesh UVs; plane/box/cylinder/sphere projections;
``texrepeat``/``texuniform``), sampled bilinearly with no mip-maps; ``geom_rgba``, or ``mat_rgba``
where the geom's rgba is the default (MuJoCo's rule); spot, directional and point lights with
attenuation, cutoff and exponent, per-light ambient, the headlight; Blinn-Phong specular from
``mat_specular``/``mat_shininess``; ``mat_emission``; ray-traced hard shadows for ``castshadow``
lights (off unless a light casts one: LIBERO's do not, and robosuite shows none); the skybox;
supersampling (``samples_per_pixel``). What it does not do, and how this module meets it:

- sRGB textures: OpenGL (MuJoCo 3.17) samples textures of ``colorspace="sRGB"`` as sRGB, i.e.
  linearized (a stored 127 renders as 54), Warp as stored: the Warp copy holds them linearized
  (LIBERO's floor ``texplane``; without it the object suite's floor differs by ~38 levels);
- specular at ``shininess`` 0: Warp skips it, OpenGL's exponent 0 gives full specular (LIBERO's
  table, specular 0.2): the Warp copy of the model gets shininess 1e-6 there;
- specular on textured geoms: OpenGL (GL_MODULATE, single colour) multiplies it by the texture,
  Warp adds it untextured: the Warp copy scales such materials' ``mat_specular`` by their texture's
  mean colour (one grey factor, neither per channel nor per texel);
- mip-mapping: OpenGL samples textures trilinearly from mip-maps, Warp samples the full-resolution
  texture, which aliases (LIBERO's objects have 1-4k textures a few pixels wide): the Warp copy's
  textures are box-filtered to at most ``texture_texels`` (default: the render size) texels a side
  and interpolated back to their size: one mip level per texture, where OpenGL picks one per pixel
  (measured: no single level suits both cameras; the render size is within ~1 level of the best);
- MSAA: OpenGL antialiases edges with 4 samples; Warp supersamples 2x2 by default (4x the work);
- transparency: Warp draws every geom of alpha > 0 opaque; OpenGL blends those below 0.995. Geoms
  whose alpha is below ``hide_alpha`` (0.5) are hidden in the Warp copy (goal suite: the wine
  rack's glass, alpha 0.1), the rest drawn opaque;
- reflections: OpenGL mirrors the scene in one reflective plane or box top (LIBERO's stove top,
  reflectance 0.5, white in the agentview); Warp has none;
- cube textures: Warp samples them as 2D images with its box/cylinder mapping; a cube from one
  image (LIBERO's wooden table and legs) looks like OpenGL's cube map up to each face's orientation;
  one of six separate faces would not (none visible in the scenes measured);
- lighting per pixel (Warp) against OpenGL's per vertex (Gouraud; MuJoCo draws planes as grids);
  sites, which MuJoCo draws where their alpha > 0 (LIBERO hides all); fog and haze (off in
  robosuite); and Warp truncates colours to 8 bits where OpenGL rounds.

``WarpRenderer.edits`` (``warp_edits``) lists what was changed for a scene.

Measured (2-core x86-64 CPU shared with other jobs, load ~2; Warp's CPU device; MuJoCo 3.17.0,
Warp 1.18.0; ``python -m bench.libero_frames``, task 0 of each suite at init state 0): mean absolute
difference of Warp against the reference in 0-255 levels per channel, agentview / wrist, with none
of the changes above (and one sample per pixel) in brackets:

    128 px   spatial 4.28 / 4.84 (14.5 / 14.7)   object 5.73 / 5.27 (38.1 / 47.4)
             goal    4.83 / 5.58 (14.7 / 14.6)   long   3.44 / 5.81 (4.8 / 18.7)
    256 px   spatial 3.90 / 4.28 (13.8 / 13.8)   object 3.92 / 3.00 (37.9 / 47.1)
             goal    4.45 / 4.71 (13.8 / 13.5)   long   2.68 / 5.73 (3.0 / 18.3)

1-9% of the pixels differ by more than 16 levels: edges, fine texture (the pots' and the dark
wood's grain), the stove's reflection, the specular's colour on the wooden table. The reference
against LIBERO: 0.0 everywhere. Both cameras of one world take Warp 240-490 ms at 128 px and
0.6-1.6 s at 256 px (2x2 samples; C MuJoCo 170-310 ms); a first call 5-10 s more (Warp's kernels
and XLA compile).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os

import numpy as np

CAMERAS = ("agentview", "robot0_eye_in_hand")   # LIBERO's observation keys, less "_image"
GEOM_GROUPS = (1, 2)            # robosuite's vopt: MjvOption's default groups 0-2, 0 (collision) off
MAX_GEOM = 1000                 # robosuite's MjvScene(maxgeom=1000)
DEFAULT_RESOLUTION = 128        # LIBERO's OffScreenRenderEnv camera_heights / camera_widths
HIDE_ALPHA = 0.5
SHININESS_ZERO = 1e-6           # Warp skips specular at exponent 0; OpenGL's exponent 0 is full specular
CAMERA_FIELDS = ("cam_pos", "cam_quat", "cam_fovy", "cam_mode", "cam_bodyid", "cam_targetbodyid",
                 "cam_projection", "cam_sensorsize", "cam_intrinsic", "cam_ipd")
_POSE_FIELDS = ("xpos", "xquat", "xmat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat", "cam_xpos",
                "cam_xmat", "subtree_com")
_IMPL_POSE_FIELDS = ("light_xpos", "light_xdir")       # MJX keeps these on data._impl


class RenderError(ValueError):
    """A renderer's argument or input that is missing or of the wrong form; the message names it."""


# ---------------------------------------------------------------------- shared checks

def _model_of(scene_or_model, model=None):
    """The host MjModel: ``model`` if given, else the TaskScene's (compiled afresh) or the MjModel itself."""
    import mujoco

    if model is not None:
        if not isinstance(model, mujoco.MjModel):
            raise RenderError(f"model: expected a mujoco.MjModel, got {type(model).__name__}")
        return model
    if isinstance(scene_or_model, mujoco.MjModel):
        return scene_or_model
    if hasattr(scene_or_model, "model") and hasattr(scene_or_model, "xml_path"):
        return scene_or_model.model()
    raise RenderError(f"scene: expected an exported TaskScene (envs.libero.scene) or a mujoco.MjModel, "
                      f"got {type(scene_or_model).__name__}")


def _check_resolution(resolution) -> int:
    if not isinstance(resolution, (int, np.integer)) or isinstance(resolution, bool) or not 32 <= resolution <= 1024:
        raise RenderError(f"resolution: expected an int render size in 32..1024 (square frames), got {resolution!r}")
    return int(resolution)


def _camera_ids(m, cameras) -> list[int]:
    if isinstance(cameras, str) or not cameras or not all(isinstance(c, str) for c in cameras):
        raise RenderError(f"cameras: expected a non-empty sequence of camera names, got {cameras!r}")
    names = [m.camera(i).name for i in range(m.ncam)]
    gone = [c for c in cameras if c not in names]
    if gone:
        raise RenderError(f"cameras: expected names of the model's cameras {names}, got {gone}")
    return [names.index(c) for c in cameras]


def camera_params(m, cameras=CAMERAS) -> dict:
    """{camera: {field: value}} of the model fields that place a camera and set its intrinsics."""
    ids = _camera_ids(m, cameras)
    return {c: {f: np.array(getattr(m, f)[i]) for f in CAMERA_FIELDS} for c, i in zip(cameras, ids)}


def camera_differences(a, b, cameras=CAMERAS) -> dict[str, float]:
    """{"camera.field": max |a - b|} where two models' cameras differ (empty: the same cameras)."""
    pa, pb = camera_params(a, cameras), camera_params(b, cameras)
    out = {}
    for c in cameras:
        for f in CAMERA_FIELDS:
            x, y = pa[c][f].astype(np.float64), pb[c][f].astype(np.float64)
            if x.shape != y.shape or not np.array_equal(x, y):
                out[f"{c}.{f}"] = math.inf if x.shape != y.shape else float(np.abs(x - y).max())
    return out


def to_policy(upright: np.ndarray) -> np.ndarray:
    """Upright frames (..., H, W, 3) in eval/libero.py's orientation: robosuite's OpenGL-convention
    ``raw`` is ``upright[::-1]`` and the policy gets ``raw[::-1, ::-1]``, i.e. ``upright[:, ::-1]``."""
    return upright[..., :, ::-1, :]


def libero_frames(obs: dict, cameras=CAMERAS) -> np.ndarray:
    """(2, H, W, 3) uint8 from a LIBERO observation, as eval/libero.py hands them to a policy."""
    return np.stack([np.ascontiguousarray(obs[f"{c}_image"][::-1, ::-1]) for c in cameras])


def _batch_of(data, what: str) -> int:
    """The batch size of batched MJX data, checked: an ``mjx.Data`` whose qpos is (B, nq)."""
    from mujoco import mjx

    if not isinstance(data, mjx.Data):
        raise RenderError(f"data: expected batched MJX data (mujoco.mjx.Data, as MjxStepper.reset/step return), "
                          f"got {type(data).__name__}")
    shape = tuple(getattr(data.qpos, "shape", ()))
    if len(shape) != 2:
        raise RenderError(f"data: expected batched MJX data, qpos of shape (B, nq), got qpos of shape {shape} "
                          f"(one unbatched world: add a leading axis, as MjxStepper's data have)")
    if what == "warp" and data.impl != mjx.Impl.WARP:
        raise RenderError(f"data: expected MJX-Warp data (impl='warp'), got impl {data.impl}")
    return shape[0]


# ---------------------------------------------------------------------- what Warp gets instead

@dataclasses.dataclass
class WarpEdits:
    """The model as Warp's renderer is given it (see the module docstring: what Warp does not do)."""

    model: object                        # host MjModel copy for the render context (prefiltered textures)
    mat_shininess: np.ndarray            # (nmat,) for the MJX model
    mat_specular: np.ndarray             # (nmat,)
    geom_rgba: np.ndarray                # (ngeom, 4)
    shininess_fixed: list[str]           # materials with shininess 0 (and specular > 0)
    specular_scaled: dict[str, float]    # material -> factor (its texture's mean colour)
    srgb_linearized: list[str]           # sRGB textures, stored linearized (OpenGL samples them as sRGB)
    textures_filtered: dict[str, int]    # texture -> mip level (box filter by 2**level)
    hidden: list[str]                    # geoms of alpha < hide_alpha
    opaque: list[str]                    # geoms of alpha in [hide_alpha, 0.995): blended by OpenGL, opaque here
    reflective: list[str]                # visible planes/boxes with reflectance > 0 (OpenGL mirrors one)
    visible_sites: int                   # sites MuJoCo draws (alpha > 0, groups 0-2); Warp draws none

    def summary(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items()
                if k not in ("model", "mat_shininess", "mat_specular", "geom_rgba")}


def _texture_pixels(m, t: int) -> np.ndarray:
    n = int(m.tex_width[t] * m.tex_height[t] * m.tex_nchannel[t])
    return m.tex_data[m.tex_adr[t]:m.tex_adr[t] + n].reshape(m.tex_height[t], m.tex_width[t], m.tex_nchannel[t])


def _mip(img: np.ndarray, level: int) -> np.ndarray:
    """(h, w, c) uint8 box-filtered by 2**level and interpolated back to (h, w) (bilinear)."""
    from PIL import Image

    h, w, c = img.shape
    mode = {1: "L", 2: "LA", 3: "RGB", 4: "RGBA"}[c]
    k = 2 ** level
    p = Image.fromarray(np.ascontiguousarray(img), mode=mode)
    p = p.resize((max(1, w // k), max(1, h // k)), Image.BOX).resize((w, h), Image.BILINEAR)
    return np.asarray(p, np.uint8).reshape(h, w, c)


def warp_edits(m, *, texture_texels: int | None = DEFAULT_RESOLUTION, hide_alpha: float = HIDE_ALPHA,
               geom_groups=GEOM_GROUPS) -> WarpEdits:
    """The model changes that bring Warp's renderer closer to MuJoCo's OpenGL one (module docstring).
    ``m`` is left as it is; ``texture_texels=None`` leaves the textures unfiltered."""
    import mujoco

    if texture_texels is not None and (not isinstance(texture_texels, (int, np.integer)) or texture_texels < 1):
        raise RenderError(f"texture_texels: expected a positive int or None, got {texture_texels!r}")
    if not isinstance(hide_alpha, (int, float)) or not 0 <= hide_alpha <= 1:
        raise RenderError(f"hide_alpha: expected a number in [0, 1], got {hide_alpha!r}")
    host = copy.copy(m)                                  # mj_copyModel: the caller's model is untouched
    rgb_tex = m.mat_texid[:, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] if m.nmat else np.zeros(0, int)
    shin, spec = np.array(m.mat_shininess, np.float32), np.array(m.mat_specular, np.float32)
    fixed = [m.material(i).name for i in range(m.nmat) if shin[i] == 0 and spec[i] > 0]
    shin = np.where(shin == 0, np.float32(SHININESS_ZERO), shin)
    srgb = []                           # OpenGL samples sRGB textures as sRGB (linearized); Warp as stored
    for t in range(m.ntex):
        if m.tex_colorspace[t] == mujoco.mjtColorSpace.mjCOLORSPACE_SRGB and m.tex_adr[t] >= 0:
            px = _texture_pixels(host, t)
            rgb = px[..., :3].astype(np.float64) / 255.0
            lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
            px[..., :3] = np.clip(np.round(lin * 255.0), 0, 255).astype(np.uint8)   # a view: writes host's data
            srgb.append(m.texture(t).name or f"texture {t}")
    filtered = {}
    if texture_texels is not None:
        for t in range(m.ntex):
            if m.tex_type[t] == mujoco.mjtTexture.mjTEXTURE_SKYBOX or m.tex_adr[t] < 0:
                continue
            w, h = int(m.tex_width[t]), int(m.tex_height[t])
            faces = h // w if m.tex_type[t] == mujoco.mjtTexture.mjTEXTURE_CUBE and h == 6 * w else 1
            side = max(w, h // faces)
            level = max(0, math.ceil(math.log2(side / texture_texels))) if side > texture_texels else 0
            if level == 0:
                continue
            px = _texture_pixels(host, t)
            out = np.concatenate([_mip(f, level) for f in np.split(px, faces, axis=0)], axis=0)
            host.tex_data[host.tex_adr[t]:host.tex_adr[t] + out.size] = out.ravel()
            filtered[m.texture(t).name or f"texture {t}"] = level
    scaled = {}
    for i in range(m.nmat):
        t = int(rgb_tex[i])
        if t >= 0 and spec[i] > 0:
            f = float(_texture_pixels(host, t)[..., :3].mean() / 255.0)
            spec[i] *= f
            scaled[m.material(i).name] = round(f, 4)
    rgba = np.array(m.geom_rgba, np.float32)
    vis = np.isin(m.geom_group, list(geom_groups))
    default = np.all(rgba == np.array([0.5, 0.5, 0.5, 1.0], np.float32), axis=1) & (m.geom_matid >= 0)
    alpha = np.where(default, m.mat_rgba[np.maximum(m.geom_matid, 0), 3], rgba[:, 3])
    hide = vis & (alpha > 0) & (alpha < hide_alpha)
    rgba[hide] = 0.0                                     # alpha 0: Warp's ray cast skips the geom
    name = lambda g: m.geom(int(g)).name or f"geom {int(g)}"          # noqa: E731
    flat = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_BOX))
    refl = [name(g) for g in np.flatnonzero(vis & (m.geom_matid >= 0) & np.isin(m.geom_type, flat))
            if m.mat_reflectance[m.geom_matid[g]] > 0]
    sites = int(np.sum((m.site_rgba[:, 3] > 0) & (m.site_group <= 2))) if m.nsite else 0
    return WarpEdits(model=host, mat_shininess=shin, mat_specular=spec, geom_rgba=rgba, shininess_fixed=fixed,
                     specular_scaled=scaled, srgb_linearized=srgb, textures_filtered=filtered,
                     hidden=[name(g) for g in np.flatnonzero(hide)],
                     opaque=[name(g) for g in np.flatnonzero(vis & (alpha >= hide_alpha) & (alpha < 0.995))],
                     reflective=refl, visible_sites=sites)


# ---------------------------------------------------------------------- MJX-Warp

class WarpRenderer:
    """LIBERO's cameras from batched MJX-Warp data: ``renderer(data)`` -> (B, 2, H, W, 3) uint8 jax array,
    in eval/libero.py's orientation. ``batch`` is fixed (Warp sizes its buffers for it).

    ``model``/``mx``: the host MjModel and its MJX-Warp model, to share MjxStepper's (``st.model``,
    ``st.mx``); by default the scene's, put afresh. ``samples_per_pixel``: supersampling per axis
    (default: the model's ``vis.quality.offsamples`` 4 -> 2x2, like OpenGL's 4x MSAA). ``texture_texels``,
    ``hide_alpha``: ``warp_edits``' (``texture_texels`` defaults to the render size). ``edits=False``:
    Warp as it comes, for comparison: the model unchanged, one sample per pixel unless given."""

    def __init__(self, scene, batch: int, resolution: int = DEFAULT_RESOLUTION, *, model=None, mx=None,
                 cameras=CAMERAS, samples_per_pixel: int | None = None, texture_texels: int | None | str = "auto",
                 hide_alpha: float = HIDE_ALPHA, edits: bool = True):
        import jax
        import jax.numpy as jnp
        from mujoco import mjx

        m = _model_of(scene, model)
        if not isinstance(batch, (int, np.integer)) or isinstance(batch, bool) or batch < 1:
            raise RenderError(f"batch: expected a positive int (the number of worlds in the data), got {batch!r}")
        res = _check_resolution(resolution)
        ids = _camera_ids(m, cameras)
        if samples_per_pixel is None:
            samples_per_pixel = max(1, round(math.sqrt(max(1, int(m.vis.quality.offsamples))))) if edits else 1
        if not isinstance(samples_per_pixel, (int, np.integer)) or isinstance(samples_per_pixel, bool) \
                or not 1 <= samples_per_pixel <= 8:
            raise RenderError(f"samples_per_pixel: expected an int in 1..8 (per axis), got {samples_per_pixel!r}")
        if mx is not None and getattr(mx, "impl", None) != mjx.Impl.WARP:
            raise RenderError(f"mx: expected the MJX-Warp model of `model` (mjx.put_model(model, impl='warp')), "
                              f"got {type(mx).__name__} with impl {getattr(mx, 'impl', None)}")
        self.model, self.batch, self.resolution, self.cameras = m, int(batch), res, tuple(cameras)
        self.samples_per_pixel = int(samples_per_pixel)
        mx = mjx.put_model(m, impl="warp") if mx is None else mx
        self.edits = None
        if edits:
            self.edits = warp_edits(m, texture_texels=res if texture_texels == "auto" else texture_texels,
                                    hide_alpha=hide_alpha)
            mx = mx.replace(mat_shininess=jnp.asarray(self.edits.mat_shininess, mx.mat_shininess.dtype),
                            mat_specular=jnp.asarray(self.edits.mat_specular, mx.mat_specular.dtype),
                            geom_rgba=jnp.asarray(self.edits.geom_rgba, mx.geom_rgba.dtype))
        self.mx = mx
        # The context owns Warp buffers (freed with it): kept on self for the renderer's lifetime.
        self._rc = mjx.create_render_context(
            mjm=self.edits.model if edits else m, nworld=self.batch, cam_res=(res, res), render_rgb=True,
            render_depth=False, use_textures=True, use_shadows=bool(np.any(m.light_castshadow)), render_skybox=True,
            enabled_geom_groups=list(GEOM_GROUPS), cam_active=[i in ids for i in range(m.ncam)],
            samples_per_pixel=self.samples_per_pixel, background_color=(0.0, 0.0, 0.0, 1.0))
        rcp = self._rc.pytree()
        order = sorted(range(len(ids)), key=lambda k: ids[k])  # the context numbers active cameras by id

        def frames(mxr, d):
            d = mjx.refit_bvh(mxr, d, rcp)
            rgb, _, _ = mjx.render(mxr, d, rcp)
            imgs = [mjx.get_rgb(rcp, order.index(k), rgb) for k in range(len(ids))]   # (B, H, W, 3) in [0, 1]
            u8 = jnp.stack([jnp.round(i * 255.0).astype(jnp.uint8) for i in imgs], axis=1)
            return u8[..., :, ::-1, :]                       # upright -> eval/libero.py's orientation

        def frames_at(mxr, d, qpos):
            d = jax.vmap(mjx.forward, (None, 0))(mxr, d.replace(qpos=jnp.asarray(qpos, d.qpos.dtype)))
            return frames(mxr, d)

        self._frames = jax.jit(frames)
        self._frames_at = jax.jit(frames_at)

    def __call__(self, data, qpos=None):
        """(B, 2, H, W, 3) uint8 of ``data``'s poses as they stand; with ``qpos`` (B, nq), of the
        kinematics at that qpos instead (a forward pass first: e.g. the qpos robosuite's cameras sampled
        in a step, which is not the step's last)."""
        import jax

        B = _batch_of(data, "warp")
        if B != self.batch:
            raise RenderError(f"data: expected {self.batch} worlds (this renderer's batch), got {B}")
        if qpos is None:
            out = self._frames(self.mx, data)
        else:
            out = self._frames_at(self.mx, data, _check_qpos(qpos, B, self.model.nq))
        # Warp's render context is looked up when the computation runs: wait for it here, so that
        # dropping the renderer after the call cannot free the context under a pending render
        return jax.block_until_ready(out)


def _check_qpos(qpos, B: int, nq: int):
    shape, dtype = getattr(qpos, "shape", None), getattr(qpos, "dtype", None)
    if shape is None or tuple(shape) != (B, nq) or not np.issubdtype(np.dtype(dtype), np.floating):
        raise RenderError(f"qpos: expected a float array of shape ({B}, {nq}) (one qpos per world), got "
                          f"{type(qpos).__name__} of shape {shape} dtype {dtype}")
    return qpos


# ---------------------------------------------------------------------- C MuJoCo (robosuite's renderer)

class _KeepCurrentGL:
    """Restore the EGL context that was current (a robosuite env's) after making our own current:
    robosuite makes its context current once, at creation, and renders into whatever is current.
    ``mine``: our own context, not restored (it may be freed inside)."""

    def __init__(self, mine=None):
        self.mine = mine

    def __enter__(self):
        self.saved = None
        if os.environ.get("MUJOCO_GL", "").lower() == "egl":
            from OpenGL import EGL

            ctx = EGL.eglGetCurrentContext()
            if ctx and not (self.mine is not None and ctx.address == self.mine.address):
                self.saved = (EGL.eglGetCurrentDisplay(), EGL.eglGetCurrentSurface(EGL.EGL_DRAW),
                              EGL.eglGetCurrentSurface(EGL.EGL_READ), ctx)
        return self

    def __exit__(self, *exc):
        if self.saved is not None:
            from OpenGL import EGL

            EGL.eglMakeCurrent(*self.saved)


class ReferenceRenderer:
    """LIBERO's cameras rendered by C MuJoCo as robosuite's offscreen renderer does (module
    docstring): ``renderer(data)`` -> (B, 2, H, W, 3) uint8 numpy array from batched MJX data (its poses
    copied, no forward pass), in eval/libero.py's orientation; ``render_mjdata(d)`` -> (2, H, W, 3) from
    a ``mujoco.MjData`` as it stands; ``render_state(qpos, qvel)`` -> (2, H, W, 3) after a float64
    ``mj_forward`` (LIBERO's ``set_init_state``). Needs an OpenGL backend (``MUJOCO_GL=egl`` headless).
    It leaves a robosuite env's GL context current as it found it. ``close()`` (or ``with``) frees its
    own: before the interpreter exits (EGL is torn down at exit), and not by garbage collection, which
    would free MuJoCo's GL objects in whichever context is current then (a robosuite env's)."""

    def __init__(self, scene, resolution: int = DEFAULT_RESOLUTION, *, model=None, cameras=CAMERAS):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        m = _model_of(scene, model)
        res = _check_resolution(resolution)
        self.ids = _camera_ids(m, cameras)
        self.cameras, self.resolution = tuple(cameras), res
        if m.vis.global_.offwidth < res or m.vis.global_.offheight < res:
            m = copy.copy(m)             # robosuite grows the offscreen buffer the same way (update_offscreen_size)
            m.vis.global_.offwidth = max(res, m.vis.global_.offwidth)
            m.vis.global_.offheight = max(res, m.vis.global_.offheight)
        self.model = m
        self.data = mujoco.MjData(m)
        self.option = mujoco.MjvOption()
        for g in range(len(self.option.geomgroup)):
            self.option.geomgroup[g] = 1 if g in GEOM_GROUPS else 0
        with _KeepCurrentGL():
            self._renderer = mujoco.Renderer(m, height=res, width=res, max_geom=MAX_GEOM)

    def render_mjdata(self, d) -> np.ndarray:
        """(2, H, W, 3) uint8 of ``d`` as it stands (call ``mj_forward`` first for a fresh qpos)."""
        if self._renderer is None:
            raise RenderError("render: this ReferenceRenderer is closed")
        out = np.empty((len(self.ids), self.resolution, self.resolution, 3), np.uint8)
        with _KeepCurrentGL():
            for k, cam in enumerate(self.ids):
                self._renderer.update_scene(d, camera=cam, scene_option=self.option)
                out[k] = self._renderer.render()             # mujoco.Renderer flips OpenGL's rows: upright
        return to_policy(out)

    def render_state(self, qpos, qvel=None) -> np.ndarray:
        """(2, H, W, 3) uint8 at a state (qpos (nq,), qvel (nv,) or zeros) after ``mj_forward`` in float64,
        as LIBERO's ``set_init_state`` leaves its sim."""
        import mujoco

        m, d = self.model, self.data
        qpos = np.asarray(qpos, np.float64)
        qvel = np.zeros(m.nv) if qvel is None else np.asarray(qvel, np.float64)
        finite = bool(np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)))
        if qpos.shape != (m.nq,) or qvel.shape != (m.nv,) or not finite:
            raise RenderError(f"qpos, qvel: expected finite arrays of shapes ({m.nq},) and ({m.nv},), got "
                              f"{qpos.shape} and {qvel.shape}")
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        return self.render_mjdata(d)

    def __call__(self, data, qpos=None) -> np.ndarray:
        """(B, 2, H, W, 3) uint8 of batched MJX data's poses, copied as they stand; with ``qpos`` (B, nq),
        of the kinematics at that qpos (``mj_forward`` in float64), as ``WarpRenderer`` takes it."""
        import mujoco

        B = _batch_of(data, "any")
        m, d = self.model, self.data
        q = None if qpos is None else np.asarray(_check_qpos(qpos, B, m.nq), np.float64)
        if tuple(data.qpos.shape[1:]) != (m.nq,) or tuple(data.geom_xpos.shape[1:]) != (m.ngeom, 3):
            raise RenderError(f"data: expected data of this model (qpos (B, {m.nq}), geom_xpos (B, {m.ngeom}, 3)), "
                              f"got qpos {tuple(data.qpos.shape)}, geom_xpos {tuple(data.geom_xpos.shape)}")
        host = {f: np.asarray(getattr(data, f)) for f in _POSE_FIELDS + ("qpos", "qvel", "time")}
        for f in _IMPL_POSE_FIELDS:
            v = getattr(getattr(data, "_impl", None), f, None)
            host[f] = np.asarray(v if v is not None else getattr(data, f))
        out = np.empty((B, len(self.ids), self.resolution, self.resolution, 3), np.uint8)
        for b in range(B):
            for f, v in host.items():
                if f == "time":
                    d.time = float(v[b])
                else:
                    getattr(d, f)[:] = v[b].reshape(getattr(d, f).shape)
            if q is not None:
                d.qpos[:] = q[b]
                mujoco.mj_forward(m, d)
            out[b] = self.render_mjdata(d)
        return out

    def close(self) -> None:
        if self._renderer is not None:
            gl = getattr(self._renderer, "_gl_context", None)
            with _KeepCurrentGL(mine=getattr(gl, "_context", None)):   # freeing releases the thread's context
                if gl is not None:
                    gl.make_current()        # mjr_freeContext deletes GL objects in whichever context is current
                self._renderer.close()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------- LIBERO's own observation

def build_offscreen_env(suite: str, task: int, resolution: int = DEFAULT_RESOLUTION):
    """LIBERO's OffScreenRenderEnv for a task at a render size, as eval/libero.py's workers build it."""
    import logging
    import warnings

    from envs.libero import real as lib
    from envs.libero.scene import _task_info

    res = _check_resolution(resolution)
    _, _, bddl, _ = _task_info(suite, task)
    log = logging.getLogger("robosuite_logs")
    log.disabled = True
    try:
        with lib.quiet_stdout(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "The 'warn' method is deprecated", DeprecationWarning)
            from libero.libero.envs import OffScreenRenderEnv

            return OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=res, camera_widths=res)
    finally:
        log.disabled = False


def libero_observation(env, scene, init: int, cameras=CAMERAS) -> np.ndarray:
    """(2, H, W, 3) uint8: LIBERO's frames at init state ``init`` of an exported scene, from its
    OffScreenRenderEnv as an evaluation episode starts (``env.reset()``, then ``set_init_state``), with
    the export's fixture poses written into the live model between the two (the reset re-samples
    them), in eval/libero.py's orientation. (Without the reset, an env that was only built renders a
    little differently: measured 0.2 / 1.3 levels.)"""
    env.reset()
    m = env.sim.model._model
    for f in scene.fixtures:
        b = m.body(f.body).id
        m.body_pos[b], m.body_quat[b] = f.pos, f.quat
    obs = env.set_init_state(scene.init_states[init])
    return libero_frames(obs, cameras)
