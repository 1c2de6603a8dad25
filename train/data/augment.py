"""OpenVLA's training-image ops (dlimp on ``tf.image``) in pure, jittable JAX.

OpenVLA and OpenVLA-OFT build LIBERO batches with dlimp: each image is resized when it is decoded
(``dlimp.resize_image``) and, in training, augmented by ``dlimp.augment_image`` with

    random_resized_crop=dict(scale=[0.9, 0.9], ratio=[1.0, 1.0]), random_brightness=[0.2],
    random_contrast=[0.8, 1.2], random_saturation=[0.8, 1.2], random_hue=[0.05]

in that order. OFT models trained this way see a center crop of the same area at inference. Every function
here takes (..., H, W, 3) batches, keeps static shapes, has no Python control flow on traced values, and is
jitted; random ones take one ``jax.random`` key for the whole batch (image i uses row i of one draw).

What each op matches (TF 2.22 kernels, float32):
  resize            tf.image.resize(method="lanczos3", antialias=True) on float, then round (half to even),
                    clip to [0, 255], uint8: dlimp's ``resize_image``. Returns the input if it is already that size.
  crop_and_resize   tf.image.crop_and_resize, bilinear: box [y1, x1, y2, x2] in normalized coordinates, sample
                    y1*(H-1) + i*(y2-y1)*(H-1)/(h-1), rows or columns outside the image read 0.
  random_resized_crop / center_crop
                    dlimp's ``random_resized_crop`` (box height sqrt(scale/ratio), width sqrt(scale*ratio),
                    offsets uniform in [0, 1-height] and [0, 1-width], resized back to H x W) and OFT's center crop.
  adjust_brightness x + delta                           (tf.image.adjust_brightness)
  adjust_contrast   (x - mean over H, W per channel) * f + mean   (tf.image.adjust_contrast, AdjustContrastv2)
  adjust_saturation TF's AdjustSaturation kernel: its RGB->HSV, s = clip(s*f, 0, 1), its HSV->RGB
  adjust_hue        TF's AdjustHue kernel: hue + delta wrapped into [0, 1) on the (min, max) range of the pixel
  color_jitter / augment
                    dlimp's ``augment_image``: the ops above in OpenVLA's order, ``clip(x, 0, 1)`` after each.

dtype: like tf.image, ops take uint8 or float images. uint8 goes in as ``x * (1/255)`` and comes back as
``tf.image.convert_image_dtype(x, uint8, saturate=True)``, which is trunc(clip(x * 255.5, 0, 255)), not
round(x * 255); float images are taken to be in [0, 1] and stay float. ``augment`` converts once, as dlimp does.
``adjust_*`` and ``crop_and_resize`` are the bare tf.image ops (no clipping); the random ops clip as dlimp does.

Random parameters (``tied``). dlimp passes one seed to every op of ``augment_image``, and each op draws
``tf.random.stateless_uniform`` of shape () or (1,) from it, so all of them read the same uniform u: with
OpenVLA's config the crop offset is u*(1 - sqrt(0.9)) in both y and x (crops slide along the diagonal), and
brightness -0.2+0.4u, contrast 0.8+0.4u, saturation 0.8+0.4u and hue -0.05+0.1u move together. ``tied=True``
(default) reproduces that: one u per image drives all parameters. ``tied=False`` draws each one independently,
the distribution the config reads as. Different images (cameras, frames) get independent u in both modes.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

F32 = jnp.float32
BRIGHTNESS, CONTRAST, SATURATION, HUE = 0.2, (0.8, 1.2), (0.8, 1.2), 0.05   # OpenVLA's color jitter
CROP_SCALE, CROP_RATIO = 0.9, 1.0                                           # OpenVLA's random_resized_crop
# Columns of the per-image uniforms: what each parameter is drawn from.
_U_SCALE, _U_RATIO, _U_Y, _U_X, _U_BRIGHT, _U_CONTRAST, _U_SAT, _U_HUE = range(8)
# Sextant -> which of (max, mid, min) [hue] or (c, x, 0) [saturation] lands in r, g, b; row 6 is the
# saturation kernel's out-of-range default (all zero).
_SEXTANT = np.array([[0, 1, 2], [1, 0, 2], [2, 0, 1], [2, 1, 0], [1, 2, 0], [0, 2, 1], [2, 2, 2]], np.int32)


def _pair(v) -> tuple:
    return (v, v) if np.ndim(v) == 0 else tuple(v)


def _to_float(images):
    """(float32 image, original dtype): uint8 -> x * (1/255) as tf.image.convert_image_dtype; floats as they are."""
    images = jnp.asarray(images)
    if images.dtype == jnp.uint8:
        return images.astype(F32) * F32(1.0 / 255), images.dtype
    if not jnp.issubdtype(images.dtype, jnp.floating):
        raise TypeError(f"images must be uint8 or float in [0, 1], got {images.dtype}")
    return images.astype(F32), images.dtype


def _from_float(x, dtype):
    """Back to ``dtype``; uint8 as tf.image.convert_image_dtype(saturate=True): trunc(clip(x * 255.5, 0, 255))."""
    if dtype == jnp.uint8:
        return jnp.clip(x * F32(255.5), 0, 255).astype(jnp.uint8)
    return x.astype(dtype)


def _per_image(p, trailing: int):
    """A scalar or per-image parameter (shape of the batch dims), broadcastable over ``trailing`` more dims."""
    p = jnp.asarray(p, F32)
    return p.reshape(p.shape + (1,) * trailing)


def _clip01(x):
    return jnp.clip(x, 0.0, 1.0)


def _uniform(u, lo, hi):
    """tf.random.stateless_uniform's affine map of a [0, 1) draw: u * (hi - lo) + lo, in float32."""
    return u * (F32(hi) - F32(lo)) + F32(lo)


@functools.partial(jax.jit, static_argnames="size")
def resize(images, size):
    """(..., H, W, 3) uint8 -> (..., size, size, 3) uint8 as dlimp's resize_image; ``size`` an int or (h, w)."""
    images = jnp.asarray(images)
    size = _pair(size)
    if images.shape[-3:-1] == size:
        return images
    out = jax.image.resize(images.astype(F32), images.shape[:-3] + size + images.shape[-1:], "lanczos3",
                           antialias=True)
    return jnp.clip(jnp.round(out), 0, 255).astype(jnp.uint8)


def _sample_points(a1, a2, n_in: int, n_out: int):
    """crop_and_resize's sample positions along one axis: (low index, high index, fraction, inside image)."""
    if n_out > 1:
        step = (a2 - a1) * F32(n_in - 1) / F32(n_out - 1)
        pos = a1[..., None] * F32(n_in - 1) + jnp.arange(n_out, dtype=F32) * step[..., None]
    else:
        pos = (F32(0.5) * (a1 + a2) * F32(n_in - 1))[..., None]
    lo = jnp.floor(pos)
    index = lambda v: jnp.clip(v, 0, n_in - 1).astype(jnp.int32)
    return index(lo), index(jnp.ceil(pos)), pos - lo, (pos >= 0) & (pos <= n_in - 1)


@functools.partial(jax.jit, static_argnames="size")
def crop_and_resize(images, boxes, size=None):
    """tf.image.crop_and_resize (bilinear, extrapolation 0) with one box per image.

    images (..., H, W, C) any dtype; boxes (..., 4) float [y1, x1, y2, x2] normalized; size (h, w), default (H, W).
    Returns float32 (..., h, w, C) on the scale of the input (no [0, 1] conversion), as TF does.
    """
    x = jnp.asarray(images).astype(F32)
    boxes = jnp.asarray(boxes, F32)
    h_in, w_in = x.shape[-3:-1]
    h, w = (h_in, w_in) if size is None else _pair(size)
    y0, y1, fy, vy = _sample_points(boxes[..., 0], boxes[..., 2], h_in, h)       # (..., h)
    x0, x1, fx, vx = _sample_points(boxes[..., 1], boxes[..., 3], w_in, w)       # (..., w)
    rows = lambda idx: jnp.take_along_axis(x, idx[..., :, None, None], axis=-3)                # (..., h, W, C)
    cols = lambda r, idx: jnp.take_along_axis(r, idx[..., None, :, None], axis=-2)             # (..., h, w, C)
    top, bottom = rows(y0), rows(y1)
    fx, fy = fx[..., None, :, None], fy[..., :, None, None]
    tl, tr, bl, br = cols(top, x0), cols(top, x1), cols(bottom, x0), cols(bottom, x1)
    t, b = tl + (tr - tl) * fx, bl + (br - bl) * fx
    return jnp.where(vy[..., :, None, None] & vx[..., None, :, None], t + (b - t) * fy, 0.0)


def _crop_boxes(u, scale, ratio):
    """dlimp's random_resized_crop boxes from per-image uniforms ``u`` (..., 8)."""
    s = _uniform(u[..., _U_SCALE], *_pair(scale))
    log_ratio = [math.log(r) for r in _pair(ratio)]
    r = jnp.exp(_uniform(u[..., _U_RATIO], *log_ratio))
    hh, ww = _clip01(jnp.sqrt(s / r)), _clip01(jnp.sqrt(s * r))
    oy, ox = u[..., _U_Y] * (1 - hh), u[..., _U_X] * (1 - ww)
    return jnp.stack([oy, ox, oy + hh, ox + ww], axis=-1)


def _uniforms(key, batch_shape: tuple, tied: bool):
    """(*batch_shape, 8) uniforms in [0, 1): one per image broadcast to all columns if ``tied``, else eight."""
    n = math.prod(batch_shape)
    u = jax.random.uniform(key, (n, 1 if tied else 8), F32)
    return jnp.broadcast_to(u, (n, 8)).reshape(batch_shape + (8,))


@functools.partial(jax.jit, static_argnames=("scale", "ratio", "tied"))
def random_resized_crop(key, images, scale=CROP_SCALE, ratio=CROP_RATIO, *, tied=True):
    """dlimp's random_resized_crop: a box of area ``scale`` and aspect ``ratio`` (floats, or (lo, hi) ranges drawn
    uniformly, the ratio in log space) at a uniform offset per image, bilinearly resized back to H x W."""
    x, dtype = _to_float(images)
    boxes = _crop_boxes(_uniforms(key, x.shape[:-3], tied), scale, ratio)
    return _from_float(_clip01(crop_and_resize(x, boxes)), dtype)


@functools.partial(jax.jit, static_argnames="scale")
def center_crop(images, scale=CROP_SCALE):
    """OFT's inference-time center crop: the middle box of area ``scale``, bilinearly resized back to H x W."""
    x, dtype = _to_float(images)
    side = _clip01(jnp.sqrt(F32(scale)))
    off = (1 - side) / 2
    boxes = jnp.broadcast_to(jnp.stack([off, off, off + side, off + side]), x.shape[:-3] + (4,))
    return _from_float(_clip01(crop_and_resize(x, boxes)), dtype)


@jax.jit
def adjust_brightness(images, delta):
    """tf.image.adjust_brightness: x + delta; ``delta`` a scalar or one per image."""
    x, dtype = _to_float(images)
    return _from_float(x + _per_image(delta, 3), dtype)


@jax.jit
def adjust_contrast(images, factor):
    """tf.image.adjust_contrast: (x - mean) * factor + mean, the mean over H and W per image and channel."""
    x, dtype = _to_float(images)
    mean = jnp.sum(x, axis=(-3, -2), keepdims=True) / F32(x.shape[-3] * x.shape[-2])
    return _from_float(mean + (x - mean) * _per_image(factor, 3), dtype)


def _from_sextant(sextant, a, b, c):
    """Channels r, g, b picked from (a, b, c) by each pixel's sextant through _SEXTANT."""
    return jnp.take_along_axis(jnp.stack([a, b, c], -1), jnp.asarray(_SEXTANT)[sextant], axis=-1)


@jax.jit
def adjust_saturation(images, factor):
    """tf.image.adjust_saturation (TF's AdjustSaturation kernel): RGB -> HSV, s = clip(s * factor, 0, 1), back."""
    x, dtype = _to_float(images)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    v = jnp.maximum(r, jnp.maximum(g, b))
    span = v - jnp.minimum(r, jnp.minimum(g, b))
    s = jnp.where(v > 0, span / jnp.where(v > 0, v, 1), 0)
    norm = 1 / (6 * jnp.where(span > 0, span, 1))
    h = jnp.where(r == v, norm * (g - b), jnp.where(g == v, norm * (b - r) + F32(2 / 6), norm * (r - g) + F32(4 / 6)))
    h = jnp.where(span <= 0, 0, h)
    h = jnp.where(h < 0, h + 1, h)
    h = jnp.where(h >= 1, 0, h)           # a hue just below 0 that rounds to 1 (TF's kernel does the same)
    s = jnp.clip(s * _per_image(factor, 2), 0, 1)
    # HSV -> RGB
    c = s * v
    dh = h * 6
    sextant = dh.astype(jnp.int32)
    fmod2 = dh - 2 * jnp.floor(dh * 0.5)
    out = _from_sextant(sextant, c, c * (1 - jnp.abs(fmod2 - 1)), jnp.zeros_like(c)) + (v - c)[..., None]
    return _from_float(out, dtype)


@jax.jit
def adjust_hue(images, delta):
    """tf.image.adjust_hue (TF's AdjustHue kernel): hue + delta wrapped mod 1, pixel min and max kept; |delta| <= 1."""
    x, dtype = _to_float(images)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    vmax, vmin = jnp.maximum(r, jnp.maximum(g, b)), jnp.minimum(r, jnp.minimum(g, b))
    sextant = jnp.where(r < g, jnp.where(b < r, 1, jnp.where(b > g, 3, 2)), jnp.where(b < g, 0, jnp.where(b > r, 4, 5)))
    vmid = jnp.take_along_axis(jnp.stack([g, r, b], -1), (sextant % 3)[..., None], axis=-1)[..., 0]
    span = vmax - vmin
    ratio = (vmid - vmin) / jnp.where(span > 0, span, 1)
    h = jnp.where(span > 0, sextant + jnp.where(sextant % 2 == 0, ratio, 1 - ratio), 0)
    h = h + _per_image(delta, 2) * 6
    h = jnp.where(h < 0, h + 6, h)
    h = jnp.where(h >= 6, h - 6, h)
    h = jnp.where(h >= 6, h - 6, h)
    sextant = h.astype(jnp.int32)
    ratio = h - sextant
    ratio = jnp.where(sextant % 2 == 0, ratio, 1 - ratio)
    return _from_float(_from_sextant(sextant, vmax, vmin + ratio * span, vmin), dtype)


def _jitter(x, u):
    """OpenVLA's color ops on float [0, 1] images from per-image uniforms ``u`` (..., 8), clipping after each."""
    x = _clip01(adjust_brightness(x, _uniform(u[..., _U_BRIGHT], -BRIGHTNESS, BRIGHTNESS)))
    x = _clip01(adjust_contrast(x, _uniform(u[..., _U_CONTRAST], *CONTRAST)))
    x = _clip01(adjust_saturation(x, _uniform(u[..., _U_SAT], *SATURATION)))
    return _clip01(adjust_hue(x, _uniform(u[..., _U_HUE], -HUE, HUE)))


@functools.partial(jax.jit, static_argnames="tied")
def color_jitter(key, images, *, tied=True):
    """OpenVLA's color jitter: brightness +-0.2, contrast [0.8, 1.2], saturation [0.8, 1.2], hue +-0.05, in that
    order, uniform per image, clipped to [0, 1] after each op."""
    x, dtype = _to_float(images)
    return _from_float(_jitter(x, _uniforms(key, x.shape[:-3], tied)), dtype)


@functools.partial(jax.jit, static_argnames=("crop", "color", "scale", "ratio"))
def augment_from_uniforms(images, u, *, crop=True, color=True, scale=CROP_SCALE, ratio=CROP_RATIO):
    """``augment`` with its draws given: ``u`` (..., 8) in [0, 1) per image, or (...,) / (..., 1) for one uniform
    per image that drives every parameter (dlimp's shared seed; ``u = tf.random.stateless_uniform((), seed)``
    reproduces ``dlimp.augment_image(image, seed=seed)`` for that image)."""
    if not (crop or color):
        return images
    x, dtype = _to_float(images)
    u = jnp.asarray(u, F32)
    u = jnp.broadcast_to(u if u.ndim == x.ndim - 2 else u[..., None], x.shape[:-3] + (8,))
    if crop:
        x = _clip01(crop_and_resize(x, _crop_boxes(u, scale, ratio)))
    if color:
        x = _jitter(x, u)
    return _from_float(x, dtype)


@functools.partial(jax.jit, static_argnames=("crop", "color", "tied", "scale", "ratio"))
def augment(key, images, *, crop=True, color=True, tied=True, scale=CROP_SCALE, ratio=CROP_RATIO):
    """OpenVLA's training augmentation (dlimp.augment_image with OpenVLA's config): random_resized_crop, then
    brightness, contrast, saturation, hue. uint8 in, uint8 out (float [0, 1] in, float out). With ``crop`` and
    ``color`` off it returns ``images`` unchanged; see the module docstring for ``tied``."""
    if not (crop or color):
        return images
    u = _uniforms(key, jnp.shape(images)[:-3], tied)
    return augment_from_uniforms(images, u, crop=crop, color=color, scale=scale, ratio=ratio)
