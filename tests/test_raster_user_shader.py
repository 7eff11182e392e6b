"""A user's SSR shader in the raster pipeline (``ssrtruth raster --shader``, issue 15 item 3).

The example ``examples/ssr_linear.glsl`` runs on the Mitsuba G-buffers of the
bundled scenes, uploaded as in tests/test_raster_ssr.py, and its classes are
checked against its numpy port (tests/ssr_reference_user_linear.py); the
tolerances are USER_SHADER in tests/tolerances.py. Then the interface's
conventions (UV origin, optional outputs), the shipped template, and every bad
shader: one line naming the file, exit status 2, nothing written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, save_failure_images
from ssr_checks import upload_cache
from test_cli_errors import assert_nothing_written, assert_one_line_error, run_cli
from tolerances import USER_SHADER

from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason

EXAMPLE = ROOT / "examples" / "ssr_linear.glsl"

#: Scenes and parameters of the port check: the defaults, and a short, thick march.
CASES = (
    ("atrium", SSRParams()),
    ("cornell-mirror", SSRParams()),
    ("mirror-sphere", SSRParams()),
    ("table-room", SSRParams(max_steps=64, thickness=0.5)),
    ("nave", SSRParams(max_steps=64, thickness=0.5)),
)

HEADER = "#version 430\nuniform vec2 resolution;\nlayout(location = 0) out vec4 ssr_hit;\n"


def _write(tmp_path: Path, text: str, name: str = "mine.glsl") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def uploaded(_gl_session, render_cache):
    """``get(scene) -> (gbuffer, GBufferTextures)``: the 320x180 Mitsuba G-buffer and its upload."""
    yield from upload_cache(_gl_session, render_cache)


def _run(ctx, textures, shader, params=None):
    from ssrtruth.raster.ssr import check_user_trace, read_trace, user_ssr_pass

    return check_user_trace(read_trace(user_ssr_pass(ctx, textures, shader, params=params)), shader)


# ------------------------------------------------------------------ the example against its numpy port
@pytest.mark.parametrize("scene, params", CASES, ids=[f"{scene}-{i}" for i, (scene, _) in enumerate(CASES)])
def test_example_shader_classes_agree_with_its_numpy_port(gl_context, uploaded, render_cache, scene, params):
    from ssr_reference_user_linear import reference_trace_user_linear

    from ssrtruth.buffers import Trace
    from ssrtruth.classes import Outcome, classify
    from ssrtruth.raster.ssr import load_user_shader

    gbuffer, textures = uploaded(scene)
    truth = render_cache(scene)[2]
    shader = load_user_shader(EXAMPLE)
    glsl = _run(gl_context, textures, shader, params)
    port = Trace(method=shader.name, params=params.resolved(gbuffer.camera),
                 **reference_trace_user_linear(gbuffer, params=params))
    ours, theirs = classify(gbuffer, truth, glsl), classify(gbuffer, truth, port)
    reflective = gbuffer.reflective
    class_share = float((ours.code == theirs.code)[reflective].mean())
    hit_share = float((glsl.hit == port.hit)[reflective].mean())
    both = glsl.hit & port.hit
    pixel = float(np.abs(glsl.hit_pixel[both] - port.hit_pixel[both]).max(initial=0.0))
    if class_share < USER_SHADER.class_share or hit_share < USER_SHADER.hit_share or pixel > USER_SHADER.hit_pixel:
        folder = save_failure_images(f"user_shader_{scene}_{params.max_steps}", glsl_hit=glsl.hit, port_hit=port.hit,
                                     class_differs=(ours.code != theirs.code) & reflective)
        pytest.fail(f"{scene} {params}: classes {class_share}, hits {hit_share}, hit pixel {pixel} px against "
                    f"{USER_SHADER} (images in {folder})")
    # Something to agree on: the example finds correct hits and misses off screen in every case.
    assert (ours.outcome[reflective] == Outcome.CORRECT).any()
    assert (ours.outcome[reflective] == Outcome.OFFSCREEN).any()
    assert not glsl.hit[~reflective].any() and np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED)


# ------------------------------------------------------------------ the interface's conventions
def test_uv_origin_and_optional_outputs_filled_from_the_gbuffer(gl_context, uploaded, tmp_path):
    """A shader that claims each reflective pixel hits its own centre (UV gl_FragCoord.xy / resolution)
    and writes nothing else: the hit is the project pixel's centre (x = column + 0.5, y = row + 0.5 from
    the top), its position and colour are the G-buffer's there, its reason is hit; the confidence is
    clamped into [0, 1]."""
    from ssrtruth.raster.ssr import load_user_shader

    gbuffer, textures = uploaded("cornell-mirror")
    shader = load_user_shader(_write(tmp_path, HEADER + "uniform sampler2D gbuffer_normal;\nvoid main() {\n"
                                     "    bool reflective = texelFetch(gbuffer_normal, ivec2(gl_FragCoord.xy), 0).w != 0.0;\n"
                                     "    ssr_hit = vec4(gl_FragCoord.xy / resolution, 1.0, reflective ? 7.0 : 0.5);\n"
                                     "}\n"))
    assert shader.name == "mine" and shader.outputs == {"ssr_hit"}
    trace = _run(gl_context, textures, shader)
    reflective = gbuffer.reflective
    rows, cols = np.nonzero(reflective)
    assert np.array_equal(trace.hit, reflective)  # non-reflective pixels are cleared
    np.testing.assert_allclose(trace.hit_pixel[rows, cols], np.stack([cols + 0.5, rows + 0.5], axis=-1),
                               rtol=0, atol=USER_SHADER.uv_round_trip)
    np.testing.assert_array_equal(trace.hit_position[reflective], gbuffer.position[reflective])
    np.testing.assert_array_equal(trace.color[reflective], gbuffer.color[reflective])
    assert np.all(trace.end_reason[reflective] == EndReason.HIT)
    assert np.all(trace.confidence[reflective] == 1.0)
    assert not trace.march_steps.any() and not trace.refine_steps.any()


def test_every_uniform_arrives_with_its_value(gl_context, uploaded, tmp_path):
    """Matrices (column-major in GLSL), scalars and parameters as the template documents them, read
    back through the optional outputs of a hit at each pixel's own centre."""
    from ssrtruth.raster.ssr import load_user_shader

    gbuffer, textures = uploaded("cornell-mirror")
    camera = gbuffer.camera
    params = SSRParams(max_steps=77, binary_steps=5, thickness=0.375, max_distance=6.5)
    common = (HEADER + "layout(location = 1) out vec4 ssr_hit_position;\nlayout(location = 2) out ivec4 ssr_steps;\n"
              "layout(location = 3) out vec4 ssr_color;\nuniform sampler2D gbuffer_position;\n")
    head = "void main() {\n    ssr_hit = vec4(gl_FragCoord.xy / resolution, 1.0, 1.0);\n"
    matrices = load_user_shader(_write(tmp_path, common + (
        "uniform mat4 projection, inverse_projection, view_to_world, world_to_view;\n" + head +
        "    vec4 p = vec4(texelFetch(gbuffer_position, ivec2(gl_FragCoord.xy), 0).xyz, 1.0);\n"
        "    vec4 back = inverse_projection * (projection * p);\n"
        "    ssr_hit_position = vec4((world_to_view * (view_to_world * (back / back.w))).xyz, 1.0);\n"
        "    ssr_color = vec4((view_to_world * p).xyz, 1.0);\n"
        "    ssr_steps = ivec4(0);\n}\n"), "matrices.glsl"))
    scalars = load_user_shader(_write(tmp_path, common + (
        "uniform float near, far, thickness, max_distance;\nuniform int max_steps, binary_steps;\n" + head +
        "    ssr_hit_position = vec4(max_distance, resolution, 1.0);\n"
        "    ssr_color = vec4(near, far, thickness, 1.0);\n"
        "    ssr_steps = ivec4(max_steps, binary_steps, 0, 0);\n}\n"), "scalars.glsl"))
    reflective = gbuffer.reflective
    position = gbuffer.position[reflective].astype(np.float64)
    traced = _run(gl_context, textures, matrices, params)
    # P back through projection, its inverse, view_to_world and world_to_view; and P in world space.
    error = np.linalg.norm(traced.hit_position[reflective] - position, axis=-1) / np.linalg.norm(position, axis=-1)
    assert error.max() <= USER_SHADER.matrix_round_trip
    np.testing.assert_allclose(traced.color[reflective], camera.view_to_world(position), rtol=0,
                               atol=USER_SHADER.view_to_world)
    traced = _run(gl_context, textures, scalars, params)
    expected = np.float32([params.max_distance, camera.width, camera.height])
    assert np.all(traced.hit_position[reflective] == expected)
    assert np.all(traced.color[reflective] == np.float32([camera.near, camera.far, params.thickness]))
    assert np.all(traced.march_steps[reflective] == 77) and np.all(traced.refine_steps[reflective] == 5)


def test_miss_reasons_pass_through_and_unknown_codes_become_unknown(gl_context, uploaded, tmp_path):
    from ssrtruth.raster.ssr import load_user_shader

    gbuffer, textures = uploaded("cornell-mirror")
    # Left half: budget (2) with 5 march and 3 refinement steps; right half: code 9, not a miss's.
    shader = load_user_shader(_write(tmp_path, HEADER + "layout(location = 2) out ivec4 ssr_steps;\n"
                                     "void main() {\n    ssr_hit = vec4(0.0);\n"
                                     "    ssr_steps = gl_FragCoord.x < resolution.x * 0.5 ? ivec4(5, 3, 2, 0) "
                                     ": ivec4(1, 0, 9, 0);\n}\n"))
    trace = _run(gl_context, textures, shader)
    reflective = gbuffer.reflective
    left = np.zeros_like(reflective)
    left[:, : gbuffer.width // 2] = True
    assert not trace.hit.any()
    assert np.all(trace.end_reason[reflective & left] == EndReason.BUDGET)
    assert np.all(trace.march_steps[reflective & left] == 5) and np.all(trace.refine_steps[reflective & left] == 3)
    assert np.all(trace.end_reason[reflective & ~left] == EndReason.NOT_TRACED)  # "none: unknown"
    assert not trace.march_steps[~reflective].any()


def test_template_ships_with_the_package_and_runs_as_is(gl_context, uploaded, tmp_path):
    """The template compiles unchanged, declares every interface uniform with the pipeline's types
    (checked on compiling), and reports no hit, reason end, on every reflective pixel."""
    from ssrtruth.raster.programs import shader_source
    from ssrtruth.raster.ssr import USER_UNIFORMS, load_user_shader

    text = shader_source("user_ssr_template")
    for name, glsl_type in USER_UNIFORMS.items():
        assert f"uniform {glsl_type} {name};" in text, name
    gbuffer, textures = uploaded("cornell-mirror")
    trace = _run(gl_context, textures, load_user_shader(_write(tmp_path, text, "user_ssr_template.glsl")))
    assert not trace.hit.any()
    assert np.all(trace.end_reason[gbuffer.reflective] == EndReason.END)


# ------------------------------------------------------------------ bad shaders
def test_compile_error_is_the_first_error_in_one_line(gl_context, tmp_path):
    from ssrtruth.raster.ssr import compile_user_shader, load_user_shader

    path = _write(tmp_path, HEADER + "void main() {\n    ssr_hit = undeclared_thing;\n    nope();\n}\n")
    with pytest.raises(InputError) as error:
        compile_user_shader(gl_context, load_user_shader(path))
    message = str(error.value)
    assert "\n" not in message and str(path) in message and "does not compile" in message
    assert "undeclared_thing" in message and "nope" not in message  # the first error only
    assert "line 5" in message  # the file's own line number


def test_compile_error_through_the_cli_writes_nothing(gl_context, capsys, tmp_path):
    """Compiled before the scene is loaded: no Mitsuba (the test is not marked mitsuba), nothing written."""
    path = _write(tmp_path, HEADER + "void main() {\n    ssr_hit = vec3(1.0);\n}\n", "broken.glsl")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", "--shader", path, "-o", out)
    assert_one_line_error(code, err, "--shader", "broken.glsl", "does not compile", "line 5")
    assert_nothing_written(out)


@pytest.mark.parametrize("text, fragments", [
    ("#version 430\nlayout(location = 0) out vec4 colour;\nvoid main() { colour = vec4(0.0); }\n",
     ("'colour'", "not one of the interface's")),
    ("#version 430\nlayout(location = 1) out vec4 ssr_hit_position;\nvoid main() { ssr_hit_position = vec4(0); }\n",
     ("declares no output", "ssr_hit")),
    ("#version 430\n// layout(location = 0) out vec4 ssr_hit;\nvoid main() {}\n", ("declares no output",)),
    ("#version 430\nlayout(location = 1) out vec4 ssr_hit;\nvoid main() { ssr_hit = vec4(0); }\n",
     ("'ssr_hit'", "layout(location = 0) out vec4 ssr_hit;")),
    (HEADER + "layout(location = 2) out vec4 ssr_steps;\nvoid main() {}\n",
     ("'ssr_steps'", "out ivec4 ssr_steps")),
    ("layout(location = 0) out vec4 ssr_hit;\nvoid main() {}\n", ("#version",)),
], ids=["unknown-output", "no-ssr_hit", "commented-out", "wrong-location", "wrong-type", "no-version"])
def test_outputs_outside_the_interface_are_one_line_naming_the_file(capsys, tmp_path, text, fragments):
    from ssrtruth.raster.ssr import load_user_shader

    path = _write(tmp_path, text)
    with pytest.raises(InputError) as error:
        load_user_shader(path)
    message = str(error.value)
    assert "\n" not in message and str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", "--shader", path, "-o", out)  # refused before any GL or Mitsuba
    assert_one_line_error(code, err, "--shader", str(path), fragments[0])
    assert_nothing_written(out)


def test_interpolation_qualifiers_are_allowed_on_outputs(tmp_path):
    # `flat` is valid (and usual) on an integer output; the interface check must read through it.
    from ssrtruth.raster.ssr import load_user_shader

    path = _write(tmp_path, HEADER + "layout(location = 2) flat out ivec4 ssr_steps;\n"
                  "void main() { ssr_hit = vec4(0.0); ssr_steps = ivec4(0); }\n")
    shader = load_user_shader(path)
    assert "ssr_steps" in shader.outputs


@pytest.mark.parametrize("declaration, fragment", [
    ("uniform float exposure;", "uses the uniform 'exposure'"),
    ("uniform int thickness;", "'uniform float thickness;'"),
], ids=["unknown-uniform", "wrong-type"])
def test_uniforms_outside_the_interface_are_one_line(gl_context, tmp_path, declaration, fragment):
    from ssrtruth.raster.ssr import compile_user_shader, load_user_shader

    name = declaration.split()[-1].rstrip(";")
    path = _write(tmp_path, HEADER + declaration + f"\nvoid main() {{ ssr_hit = vec4(float({name})); }}\n")
    with pytest.raises(InputError) as error:
        compile_user_shader(gl_context, load_user_shader(path))
    assert "\n" not in str(error.value) and str(path) in str(error.value) and fragment in str(error.value)


@pytest.mark.parametrize("uv, fragment", [("vec2(1.5, 0.5)", "outside [0, 1]"), ("vec2(0.0 / 0.0)", "not finite")],
                         ids=["outside", "nan"])
def test_hits_at_impossible_uvs_are_refused(gl_context, uploaded, tmp_path, uv, fragment):
    from ssrtruth.raster.ssr import load_user_shader

    _, textures = uploaded("cornell-mirror")
    shader = load_user_shader(_write(tmp_path, HEADER + f"void main() {{ ssr_hit = vec4({uv}, 1.0, 1.0); }}\n"))
    with pytest.raises(InputError) as error:
        _run(gl_context, textures, shader)
    message = str(error.value)
    assert "\n" not in message and str(shader.path) in message and fragment in message and "row " in message


def test_missing_file_and_names(capsys, tmp_path):
    from ssrtruth.raster.ssr import load_user_shader

    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", "--shader", tmp_path / "absent.glsl", "-o", out)
    assert_one_line_error(code, err, "--shader", "absent.glsl", "no such file")
    assert_nothing_written(out)
    text = HEADER + "void main() { ssr_hit = vec4(0.0); }\n"
    assert load_user_shader(_write(tmp_path, text), name="engine_v2").name == "engine_v2"
    for stem, name, fragment in (("screen", None, "built-in"), ("my shader", None, "cannot name a result"),
                                 ("ok", "ssr+cm", "must be 1-40"), ("ok", "view", "built-in")):
        with pytest.raises(InputError) as error:
            load_user_shader(_write(tmp_path, text, f"{stem}.glsl"), name=name)
        assert error.value.parameter == "shader_name" and fragment in str(error.value), str(error.value)
    code, _, err = run_cli(capsys, "raster", "--shader", _write(tmp_path, text, "screen.glsl"), "-o", out)
    assert_one_line_error(code, err, "--shader-name", "'screen'", "built-in")
    code, _, err = run_cli(capsys, "raster", "--shader-name", "mine", "-o", out)
    assert_one_line_error(code, err, "--shader-name", "give the shader too")
    assert_nothing_written(out)


# ------------------------------------------------------------------ the whole command
@pytest.mark.slow  # a whole raster pipeline through the CLI
@pytest.mark.mitsuba  # the pipeline draws the scene Mitsuba loaded
def test_raster_runs_times_and_writes_the_shader_beside_the_methods(gl_context, capsys, tmp_path):
    from ssrtruth import exr
    from ssrtruth.outputs import raster_files

    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "raster", "cornell-mirror", "--size", "96x54", "--frames", "2",
                                "--cubemap-size", "16", "--method", "screen", "--shader", EXAMPLE,
                                "--shader-name", "linear_example", "-q", "-o", out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([*raster_files(["screen", "linear_example"]),
                                                             "manifest.json"])
    assert "ssr-linear_example" in stdout and "frame (linear_example)" in stdout
    timings = json.loads((out / "raster-timings.json").read_text())
    for name in ("ssr-linear_example", "composite-linear_example"):
        assert timings["passes"][name]["frames"] == 2 and len(timings["samples_ms"][name]) == 2
    assert timings["frames"]["linear_example"]["fps"] > 0
    described = timings["shaders"]["linear_example"]
    assert described["file"] == str(EXAMPLE) and len(described["sha256"]) == 64
    assert described["outputs"] == ["ssr_hit", "ssr_hit_position", "ssr_steps"]
    _, meta, _ = exr.load_trace(out / "raster-ssr-screen.exr")
    assert "shader" not in meta
    # The shader's trace: the built-in layers, its name and its file's digest in the header.
    channels, attributes = exr.read_exr(out / "raster-ssr-linear_example.exr")
    assert {"hit.A", "hit_pixel.X", "steps.I", "end_reason.I", "reflection.R"} <= set(channels)
    assert attributes["kind"] == "ssr" and attributes["method"] == "linear_example"
    assert json.loads(attributes["shader"]) == described
    assert channels["hit.A"].any()
    # A raster without the shader: its files go stale with the rest of the earlier raster.
    code, _, err = run_cli(capsys, "raster", "cornell-mirror", "--size", "96x54", "--frames", "1",
                           "--cubemap-size", "16", "--method", "screen", "-q", "-o", out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([*raster_files(["screen"]), "manifest.json"])


def test_the_depth_layers_arrive_where_the_options_render_them(gl_context, render_cache, tmp_path):
    """A shader reads the back-face depth and the second layer at its own pixel (encoded -1 where there is none:
    a hit's colour must be finite); they are the G-buffer's, bit for bit, and ``thickness_mode`` / ``layers``
    arrive as codes. Where the G-buffer lacks the layer it reads, one line names the option that renders it."""
    from ssrtruth.gt import load_scene
    from ssrtruth.gt.layers import add_layers
    from ssrtruth.raster.ssr import load_user_shader
    from ssrtruth.raster.textures import upload_gbuffer

    source = (HEADER + "layout(location = 1) out vec4 ssr_hit_position;\nlayout(location = 2) out ivec4 ssr_steps;\n"
              "layout(location = 3) out vec4 ssr_color;\nuniform int thickness_mode, layers;\n"
              "uniform sampler2D gbuffer_back_depth, gbuffer_second_depth, gbuffer_second_color, "
              "gbuffer_second_normal;\n"
              "float known(float d) { return isinf(d) ? -1.0 : d; }\nvoid main() {\n"
              "    ivec2 t = ivec2(gl_FragCoord.xy);\n"
              "    ssr_hit = vec4(gl_FragCoord.xy / resolution, 1.0, 1.0);\n"
              "    ssr_color = vec4(known(texelFetch(gbuffer_back_depth, t, 0).r),\n"
              "                     known(texelFetch(gbuffer_second_depth, t, 0).r),\n"
              "                     texelFetch(gbuffer_second_color, t, 0).r, 1.0);\n"
              "    ssr_hit_position = vec4(texelFetch(gbuffer_second_normal, t, 0).xyz, 1.0);\n"
              "    ssr_steps = ivec4(thickness_mode, layers, 0, 0);\n}\n")
    shader = load_user_shader(_write(tmp_path, source, "layers.glsl"))
    # The spheres made mirrors: their reflective pixels have a back face (the sphere's far side) and a second
    # layer (the floor or a sphere) behind them.
    plain = render_cache("mirror-sphere", mirror=("sphere-*",))[1]
    with pytest.raises(InputError, match=r"layers\.glsl.*reads gbuffer_back_depth, which this G-buffer lacks: give "
                                         r"--thickness-mode backface or --layers 2"):
        _run(gl_context, upload_gbuffer(gl_context, plain), shader, SSRParams(thickness_mode="backface", layers=2))
    gbuffer = add_layers(load_scene("mirror-sphere"), plain, mirror=("sphere-*",))
    textures = upload_gbuffer(gl_context, gbuffer)
    try:
        traced = _run(gl_context, textures, shader, SSRParams(thickness_mode="backface", layers=2))
    finally:
        textures.release()
    reflective = gbuffer.reflective
    second = np.where(gbuffer.second_valid, gbuffer.second_depth, np.inf)
    np.testing.assert_array_equal(traced.color[reflective][:, 0],
                                  np.where(np.isfinite(gbuffer.back_depth), gbuffer.back_depth, -1)[reflective])
    np.testing.assert_array_equal(traced.color[reflective][:, 1], np.where(np.isfinite(second), second, -1)[reflective])
    np.testing.assert_array_equal(traced.color[reflective][:, 2], gbuffer.second_color[reflective][:, 0])
    np.testing.assert_array_equal(traced.hit_position[reflective], gbuffer.second_normal[reflective])
    assert np.isfinite(gbuffer.back_depth[reflective]).any() and gbuffer.second_valid[reflective].any()
    assert np.all(traced.march_steps[reflective] == 1) and np.all(traced.refine_steps[reflective] == 2)
