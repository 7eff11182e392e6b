"""EXR files keep every layer bit for bit, with their names and metadata."""

from __future__ import annotations

import numpy as np
import pytest

from scene_files import write_scene
from ssrtruth import exr
from ssrtruth.buffers import GBuffer, Truth
from ssrtruth.exceptions import InputError


def bits(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.uint32) if a.dtype in (np.float32, np.int32) else a


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, gt):
    folder = tmp_path_factory.mktemp("exr")
    scene = gt.load_scene(write_scene(folder))
    return gt.render(scene, size=(40, 24), cubemap_size=8)


def test_gbuffer_and_truth_round_trip_bit_exactly(tmp_path, rendered):
    gbuffer, truth, _ = rendered
    exr.save_gbuffer(tmp_path / "g.exr", gbuffer, metadata={"scene": "test", "view": "front"})
    exr.save_truth(tmp_path / "t.exr", truth, gbuffer.camera, metadata={"scene": "test"})
    g2, meta = exr.load_gbuffer(tmp_path / "g.exr")
    t2, _ = exr.load_truth(tmp_path / "t.exr")
    assert meta["scene"] == "test" and meta["view"] == "front"
    assert g2.camera == gbuffer.camera
    assert g2.shape_names == gbuffer.shape_names
    for layer in GBuffer.LAYERS:
        a, b = getattr(gbuffer, layer.field), getattr(g2, layer.field)
        assert a.dtype == b.dtype, layer.field
        np.testing.assert_array_equal(bits(a), bits(b), err_msg=layer.field)
    for layer in Truth.LAYERS:
        a, b = getattr(truth, layer.field), getattr(t2, layer.field)
        assert a.dtype == b.dtype, layer.field
        np.testing.assert_array_equal(bits(a), bits(b), err_msg=layer.field)


def test_cubemap_round_trip_bit_exactly(tmp_path, rendered):
    cubemap = rendered[2]
    exr.save_cubemap(tmp_path / "c.exr", cubemap)
    c2, _ = exr.load_cubemap(tmp_path / "c.exr")
    np.testing.assert_array_equal(bits(c2.faces), bits(cubemap.faces))
    np.testing.assert_array_equal(c2.probe, cubemap.probe)
    np.testing.assert_array_equal(c2.proxy_min, cubemap.proxy_min)


def test_cubemap_and_truth_headers_carry_the_view_camera_and_shape_names(tmp_path, rendered):
    gbuffer, truth, cubemap = rendered
    exr.save_cubemap(tmp_path / "c.exr", cubemap, metadata={"scene": "test", "view": "front"},
                     camera=gbuffer.camera, shape_names=gbuffer.shape_names)
    exr.save_truth(tmp_path / "t.exr", truth, gbuffer.camera, metadata={"scene": "test"},
                   shape_names=gbuffer.shape_names)
    for name in ("c.exr", "t.exr"):
        _, header = exr.read_exr(tmp_path / name)
        assert exr.Camera.from_json(header["camera"]) == gbuffer.camera, name
        assert "worldToCamera" in header and "worldToNDC" in header, name
        assert header["shape_names"] == '["' + '", "'.join(gbuffer.shape_names) + '"]', name
    c2, meta = exr.load_cubemap(tmp_path / "c.exr")
    assert meta["kind"] == "cubemap" and meta["shape_names"] == list(gbuffer.shape_names)
    np.testing.assert_array_equal(bits(c2.faces), bits(cubemap.faces))


def test_layers_are_named_for_viewers(tmp_path, rendered):
    import OpenEXR

    gbuffer = rendered[0]
    exr.save_gbuffer(tmp_path / "g.exr", gbuffer)
    names = set(OpenEXR.File(str(tmp_path / "g.exr"), separate_channels=True).channels())
    for expected in ("color.R", "color.G", "color.B", "position.X", "normal.Z", "depth.Z", "reflective.A",
                     "shape.I", "r0.R", "roughness.Y"):
        assert expected in names
    header = OpenEXR.File(str(tmp_path / "g.exr")).header()
    # Imath M44f is row-vector: the transpose of our column-vector view matrix.
    np.testing.assert_allclose(header["worldToCamera"], gbuffer.camera.view_matrix.T, atol=1e-6)
    np.testing.assert_allclose(header["worldToCamera"][3, :3], gbuffer.camera.view_matrix[:3, 3], atol=1e-6)


def test_random_values_including_special_floats_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    channels = {"a.R": rng.normal(size=(7, 5)).astype(np.float32),
                "b.I": rng.integers(0, 2**32 - 1, size=(7, 5), dtype=np.uint32)}
    channels["a.R"][0, :3] = [np.inf, -np.inf, np.float32(1e-42)]  # a subnormal too
    exr.write_exr(tmp_path / "r.exr", channels, {"note": "x"})
    back, attributes = exr.read_exr(tmp_path / "r.exr")
    for key, value in channels.items():
        np.testing.assert_array_equal(bits(back[key]), bits(value))
    assert attributes["note"] == "x"


def test_missing_layer_and_wrong_kind_are_reported(tmp_path, rendered):
    gbuffer, truth, _ = rendered
    channels = gbuffer.to_channels()
    del channels["normal.Y"]
    exr.write_exr(tmp_path / "broken.exr", channels, {"kind": "gbuffer", "camera": gbuffer.camera.to_json()})
    with pytest.raises(InputError, match="missing EXR layer 'normal'"):
        exr.load_gbuffer(tmp_path / "broken.exr")
    exr.save_truth(tmp_path / "t.exr", truth, gbuffer.camera)
    with pytest.raises(InputError, match="not an ssrtruth gbuffer EXR"):
        exr.load_gbuffer(tmp_path / "t.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr")
    with pytest.raises(InputError, match="not a readable EXR"):
        exr.load_gbuffer(tmp_path / "junk.exr")


def test_trace_round_trips_bit_exactly_and_old_traces_are_refused(tmp_path, rendered):
    from ssrtruth import ssr
    from ssrtruth.buffers import Trace

    gbuffer, _, _ = rendered
    trace = ssr.trace(gbuffer, method="screen")
    exr.save_trace(tmp_path / "s.exr", trace, gbuffer.camera, metadata={"scene": "test"})
    loaded, meta, _ = exr.load_trace(tmp_path / "s.exr")
    assert loaded.method == "screen" and loaded.params == trace.params
    for layer in Trace.LAYERS:
        a, b = getattr(trace, layer.field), getattr(loaded, layer.field)
        assert a.dtype == b.dtype, layer.field
        np.testing.assert_array_equal(bits(a), bits(b), err_msg=layer.field)
    # A trace written before end reasons existed lacks end_reason.I: one clear line.
    channels, attributes = exr.read_exr(tmp_path / "s.exr")
    del channels["end_reason.I"]
    exr.write_exr(tmp_path / "old.exr", channels, attributes)
    with pytest.raises(InputError, match="missing EXR layer 'end_reason'"):
        exr.load_trace(tmp_path / "old.exr")
