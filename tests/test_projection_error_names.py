"""Library errors name parameters, not command-line flags; the CLI renames them."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth.cli import error_line
from ssrtruth.exceptions import InputError


def test_mirror_glob_matching_nothing_names_the_parameter():
    from ssrtruth.gt.materials import shape_materials

    with pytest.raises(InputError) as caught:
        shape_materials([], ["floor", "wall"], ["wall-*"])
    error = caught.value
    assert (error.parameter, error.value) == ("mirror", "wall-*")
    assert str(error).startswith("mirror 'wall-*': matches no shape (shapes: floor, wall)")
    assert error_line(error).startswith("--mirror 'wall-*': matches no shape")


def test_mirror_globs_out_of_view_are_shown_as_typed():
    from ssrtruth.gt.render import _Globs

    error = InputError.for_parameter("mirror", _Globs(["flo*", "wall"]), "the mirrored shapes are not in view")
    assert error.value == ("flo*", "wall")
    assert error_line(error) == "--mirror flo* wall: the mirrored shapes are not in view"


def test_depth_bits_names_the_parameter():
    pytest.importorskip("moderngl")
    from ssrtruth.raster.context import RasterError
    from ssrtruth.raster.gbuffer import GBufferPass

    with pytest.raises(RasterError) as caught:
        GBufferPass(ctx=None, scene=None, depth_bits=8)
    assert str(caught.value) == "depth_bits 8: must be one of 16, 24, 32"
    assert error_line(caught.value) == "--depth-bits 8: must be one of 16, 24, 32"


def test_look_from_at_the_target_names_the_parameter(gt, tmp_path):
    from ssrtruth.gt.meshes import CameraChoice, load_mesh_file

    (tmp_path / "tri.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 0 1\nf 1 2 3\n")
    with pytest.raises(InputError) as caught:
        load_mesh_file(tmp_path / "tri.obj", camera=CameraChoice(look_from=(1, 1, 1), look_at=(1, 1, 1)))
    assert caught.value.parameter == "look_from"
    assert "--" not in str(caught.value)
    assert error_line(caught.value) == "--look-from [1.0, 1.0, 1.0]: equals the point looked at; " \
                                       "the camera needs a direction"
    assert np.allclose(caught.value.value, [1, 1, 1])
