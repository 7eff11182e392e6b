"""Both directions of the sRGB transfer function (:mod:`ssrtruth.images`)."""

from __future__ import annotations

import numpy as np

from ssrtruth.images import srgb_decode, srgb_encode


def test_srgb_decode_inverts_encode():
    linear = np.linspace(0.0, 1.0, 10001)
    np.testing.assert_allclose(srgb_decode(srgb_encode(linear)), linear, atol=1e-12)
    levels = np.arange(256) / 255.0
    np.testing.assert_allclose(srgb_encode(srgb_decode(levels)), levels, atol=1e-12)


def test_srgb_decode_is_the_pre_refactor_texture_decoding():
    encoded = np.random.default_rng(3).integers(0, 256, size=(16, 16, 3)) / 255.0
    # Pre-refactor formula: gt/meshes.py ``_srgb_to_linear``.
    expected = np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)
    np.testing.assert_array_equal(srgb_decode(encoded), expected)
    # Reference points of IEC 61966-2-1: the linear segment, mid grey, white.
    assert srgb_decode(0.04045) == 0.04045 / 12.92
    assert abs(float(srgb_decode(0.5)) - 0.21404114) < 1e-8
    assert srgb_decode(1.0) == 1.0
