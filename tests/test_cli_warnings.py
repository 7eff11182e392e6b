"""Loader warnings reach the user as one line each, without Python's source locations."""

from __future__ import annotations

import pytest
from test_cli_errors import run_cli


@pytest.mark.mitsuba  # `ssrtruth render` of a mesh file
def test_missing_texture_is_a_one_line_warning(capsys, tmp_path):
    (tmp_path / "quad.mtl").write_text("newmtl painted\nKd 0.2 0.4 0.6\nmap_Kd missing.png\n")
    (tmp_path / "quad.obj").write_text("mtllib quad.mtl\nv -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\n"
                                       "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl painted\nf 1/1 4/4 3/3 2/2\n"
                                       "v -0.2 0 -0.2\nv 0.2 0 -0.2\nv 0 0.5 0\nf -3 -1 -2\n")
    code, _, err = run_cli(capsys, "render", tmp_path / "quad.obj", "--mirror-floor", "--size", "32x24",
                           "--cubemap-size", "4", "-q", "-o", tmp_path / "out")
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "missing.png" in line]
    assert len(warnings) == 1 and warnings[0].startswith("ssrtruth: warning: "), err
    assert "UserWarning" not in err and ".py:" not in err
