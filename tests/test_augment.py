"""train/data/augment.py: parity with tf.image and dlimp's augment_image (skipped without TensorFlow), and the
properties the training pipeline relies on (keys, shapes, dtypes, switches)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from train.data import augment as A

N, S = 4, 32          # images per batch, side: every op below compiles for this shape (and a few others)


def _random_u8(seed: int, n: int = N, size: int = S) -> np.ndarray:
    """Noise with a quarter of the pixels from a small palette: grays, pure colors and ties between channels,
    the branches of TF's HSV code."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    palette = np.array([0, 1, 64, 128, 200, 254, 255], np.uint8)
    mask = rng.random((n, size, size)) < 0.25
    img[mask] = rng.choice(palette, (int(mask.sum()), 3))
    return img


def _smooth_u8(n: int, size: int) -> np.ndarray:
    y, x = np.meshgrid(np.linspace(0, 1, size), np.linspace(0, 1, size), indexing="ij")
    chans = [np.sin(2 * np.pi * (x * (k + 1) + y * (c + 1)) / 3 + k) for k in range(n) for c in range(3)]
    return np.round(127.5 + 120 * np.stack(chans, -1).reshape(size, size, n, 3).transpose(2, 0, 1, 3)).astype(np.uint8)


def _diff(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))


def test_resize_matches_dlimp():
    tf = pytest.importorskip("tensorflow")
    for src, dst in ((64, 32), (32, 48)):
        imgs = np.concatenate([_random_u8(src, 2, src), _smooth_u8(2, src)])
        ref = tf.cast(tf.clip_by_value(tf.round(tf.image.resize(imgs, (dst, dst), method="lanczos3",
                                                                  antialias=True)), 0, 255), tf.uint8).numpy()
        out = np.asarray(A.resize(imgs, dst))
        assert out.shape == (4, dst, dst, 3) and out.dtype == np.uint8
        assert _diff(out, ref) <= 1, (src, dst, _diff(out, ref))
        assert np.mean(out == ref) > 0.99, (src, dst)
    same = _random_u8(1)
    assert A.resize(same, S) is same or np.array_equal(A.resize(same, S), same)
    assert np.array_equal(tf.cast(tf.round(tf.image.resize(same, (S, S), method="lanczos3", antialias=True)),
                                  tf.uint8).numpy(), same)   # TF's same-size resize is the identity too


def test_crop_and_resize_matches_tf():
    tf = pytest.importorskip("tensorflow")
    x = _random_u8(2).astype(np.float32) / 255
    side = math.sqrt(0.9)
    boxes = np.array([[0.0, 0.0, 1.0, 1.0],
                      [0.01, 0.04, 0.01 + side, 0.04 + side],
                      [0.3, -0.2, 0.9, 0.7],          # leaves the image on the left: columns read 0
                      [0.8, 0.6, 0.1, 0.2]], np.float32)  # flipped
    for size in (None, (20, 28)):
        ref = tf.image.crop_and_resize(x, boxes, np.arange(N, dtype=np.int32), size or (S, S)).numpy()
        out = np.asarray(A.crop_and_resize(x, boxes, size))
        assert out.shape == ref.shape and _diff(out, ref) <= 1e-5, (size, _diff(out, ref))
    assert np.array_equal(np.asarray(A.crop_and_resize(x, boxes))[0], x[0])


def test_center_crop_matches_oft():
    tf = pytest.importorskip("tensorflow")
    imgs = np.concatenate([_random_u8(3, 2), _smooth_u8(2, S)])
    # OpenVLA-OFT's center_crop_image / crop_and_resize (experiments/robot/openvla_utils.py)
    side = tf.clip_by_value(tf.sqrt(0.9), 0, 1)
    off = (1 - side) / 2
    boxes = tf.tile(tf.stack([off, off, off + side, off + side])[None], [N, 1])
    x = tf.image.crop_and_resize(tf.image.convert_image_dtype(imgs, tf.float32), boxes, tf.range(N), (S, S))
    ref = tf.image.convert_image_dtype(tf.clip_by_value(x, 0, 1), tf.uint8, saturate=True).numpy()
    out = np.asarray(A.center_crop(imgs))
    assert out.dtype == np.uint8 and _diff(out, ref) <= 1 and np.mean(out == ref) > 0.999, _diff(out, ref)


def test_color_ops_match_tf():
    tf = pytest.importorskip("tensorflow")
    u8 = _random_u8(4)
    x = u8.astype(np.float32) * np.float32(1 / 255)
    x[1] = np.random.default_rng(5).random((S, S, 3), np.float32)           # off the uint8 grid
    cases = {"brightness": (A.adjust_brightness, tf.image.adjust_brightness, [-0.2, -0.05, 0.1, 0.2]),
             "contrast": (A.adjust_contrast, tf.image.adjust_contrast, [0.8, 0.95, 1.1, 1.2]),
             "saturation": (A.adjust_saturation, tf.image.adjust_saturation, [0.8, 1.0, 1.15, 1.2]),
             "hue": (A.adjust_hue, tf.image.adjust_hue, [-0.05, 0.02, 0.05, -0.6])}
    for name, (ours, theirs, params) in cases.items():
        p = np.asarray(params, np.float32)
        ref = np.stack([theirs(x[i], p[i]).numpy() for i in range(N)])
        out = np.asarray(ours(x, p))
        assert _diff(out, ref) <= 1e-5, (name, _diff(out, ref))
        assert _diff(out, x) > 0.01, name                        # the parameters do something
        ref8 = np.stack([theirs(u8[i], p[i]).numpy() for i in range(N)])
        out8 = np.asarray(ours(u8, p))
        assert out8.dtype == np.uint8 and _diff(out8, ref8) <= 1, (name, _diff(out8, ref8))


def _dlimp_augment(image, seed, tf):
    """dlimp.augment_image(image, seed=seed, **OpenVLA's image_augment_kwargs), its TF code inlined; ``image`` is
    (1, H, W, 3) uint8 as in OpenVLA's frame transform (window size 1)."""
    x = tf.image.convert_image_dtype(image, tf.float32)
    # dlimp.augmentations.random_resized_crop(x, scale=[0.9, 0.9], ratio=[1.0, 1.0], seed=seed)
    scale, log_ratio = (0.9, 0.9), (tf.math.log(1.0), tf.math.log(1.0))
    scales = tf.random.stateless_uniform((1,), seed, scale[0], scale[1])
    ratios = tf.exp(tf.random.stateless_uniform((1,), seed, log_ratio[0], log_ratio[1]))
    hh, ww = tf.clip_by_value(tf.sqrt(scales / ratios), 0, 1), tf.clip_by_value(tf.sqrt(scales * ratios), 0, 1)
    oy = tf.random.stateless_uniform((1,), seed, 0, 1 - hh)
    ox = tf.random.stateless_uniform((1,), seed, 0, 1 - ww)
    x = tf.image.crop_and_resize(x, tf.stack([oy, ox, oy + hh, ox + ww], axis=1), tf.range(1), (S, S))
    x = tf.clip_by_value(x, 0, 1)
    x = tf.clip_by_value(tf.image.stateless_random_brightness(x, 0.2, seed), 0, 1)
    x = tf.clip_by_value(tf.image.stateless_random_contrast(x, 0.8, 1.2, seed), 0, 1)
    x = tf.clip_by_value(tf.image.stateless_random_saturation(x, 0.8, 1.2, seed), 0, 1)
    x = tf.clip_by_value(tf.image.stateless_random_hue(x, 0.05, seed), 0, 1)
    return tf.image.convert_image_dtype(x, tf.uint8, saturate=True).numpy()[0]


def test_augment_matches_dlimp():
    tf = pytest.importorskip("tensorflow")
    imgs = np.concatenate([_random_u8(6, 2), _smooth_u8(2, S)])
    seeds = [tf.constant([11 + i, 3 * i], tf.int32) for i in range(N)]
    ref = np.stack([_dlimp_augment(imgs[i:i + 1], seeds[i], tf) for i in range(N)])
    u = np.array([tf.random.stateless_uniform((), s).numpy() for s in seeds], np.float32)  # dlimp's one draw
    out = np.asarray(A.augment_from_uniforms(imgs, u))
    assert out.dtype == np.uint8 and _diff(out, ref) <= 1 and np.mean(out == ref) > 0.999, _diff(out, ref)
    assert _diff(out, imgs) > 10


def test_augment_keys_shapes_and_switches():
    imgs = _random_u8(7)
    key = jax.random.key(0)
    a, b = np.asarray(A.augment(key, imgs)), np.asarray(A.augment(key, imgs))
    c = np.asarray(A.augment(jax.random.key(1), imgs))
    assert a.shape == imgs.shape and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    off = A.augment(key, imgs, crop=False, color=False)
    assert off.dtype == np.uint8 and np.array_equal(off, imgs)
    same = np.repeat(imgs[:1], N, 0)                         # each image draws its own parameters
    out = np.asarray(A.augment(key, same))
    assert all(not np.array_equal(out[0], out[i]) for i in range(1, N))
    # leading dims fold into the batch: (2, 2, H, W, 3) is the (4, H, W, 3) batch
    nested = np.asarray(A.augment(key, imgs.reshape(2, 2, S, S, 3)))
    assert np.array_equal(nested.reshape(imgs.shape), a)
    # crop only / color only: the pieces of the same draw
    u = A._uniforms(key, (N,), True)
    crop_only = np.asarray(A.augment(key, imgs, color=False))
    assert np.array_equal(crop_only, np.asarray(A.augment_from_uniforms(imgs, u, color=False)))
    assert not np.array_equal(crop_only, a) and not np.array_equal(np.asarray(A.augment(key, imgs, crop=False)), a)


def test_draws_tied_and_untied():
    key = jax.random.key(2)
    tied, free = np.asarray(A._uniforms(key, (64,), True)), np.asarray(A._uniforms(key, (64,), False))
    assert tied.shape == free.shape == (64, 8) and (tied == tied[:, :1]).all()
    assert np.abs(np.corrcoef(free.T) - np.eye(8)).max() < 0.5 and 0 <= free.min() and free.max() < 1
    for u, same_offsets in ((tied, True), (free, False)):
        boxes = np.asarray(A._crop_boxes(u, 0.9, 1.0))
        side = np.float32(math.sqrt(0.9))
        np.testing.assert_allclose(boxes[:, 2:] - boxes[:, :2], side, atol=1e-6)
        assert boxes.min() >= 0 and boxes.max() <= 1 + 1e-6
        assert np.array_equal(boxes[:, 0], boxes[:, 1]) == same_offsets   # dlimp's crops slide on the diagonal


def test_center_crop_is_the_middle_random_crop():
    imgs = _random_u8(8)
    center = np.asarray(A.center_crop(imgs))
    assert np.array_equal(center, np.asarray(A.augment_from_uniforms(imgs, np.full(N, 0.5, np.float32),
                                                                     color=False)))
    assert np.mean(center != imgs) > 0.5
    assert np.array_equal(np.asarray(A.crop_and_resize(imgs, np.tile([0.0, 0.0, 1.0, 1.0], (N, 1)))), imgs)
