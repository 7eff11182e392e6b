import numpy as np
import pytest

from ssrtruth.cube import direction_to_texel, texel_directions
from ssrtruth.optics import r0_from_conductor, r0_from_ior, reflect, schlick_fresnel


def test_r0_is_squared():
    # The thesis omits the square; glass (1.5) in air reflects 4 % at normal incidence.
    assert r0_from_ior(1.5) == pytest.approx(0.04)
    assert r0_from_conductor(0.0, 1.0) == pytest.approx(1.0)  # Mitsuba's material="none"


def test_schlick_limits_and_value():
    r0 = np.array([0.04, 0.5, 1.0])
    np.testing.assert_allclose(schlick_fresnel(r0, np.ones(())), r0, atol=1e-7)
    np.testing.assert_allclose(schlick_fresnel(r0, np.zeros(())), 1.0, atol=1e-7)
    assert schlick_fresnel(np.float32(0.04), np.float32(0.5)) == pytest.approx(0.04 + 0.96 * 0.5**5, rel=1e-6)


def test_reflect_is_mirror_about_normal():
    d = np.array([0.3, -0.8, 0.1])
    n = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(reflect(d, n), [0.3, 0.8, 0.1])
    np.testing.assert_allclose(reflect(d, -n), [0.3, 0.8, 0.1])


def test_cube_texels_round_trip():
    n = 16
    dirs = texel_directions(n)
    face, row, col = direction_to_texel(dirs, n)
    f, r, c = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
    np.testing.assert_array_equal(face, f)
    np.testing.assert_array_equal(row, r)
    np.testing.assert_array_equal(col, c)
    # OpenGL's table: +X face centre looks along +X, its row 0 looks up (+Y).
    assert dirs[0, n // 2, n // 2, 0] > 0.99
    assert dirs[0, 0, n // 2, 1] > 0.5
