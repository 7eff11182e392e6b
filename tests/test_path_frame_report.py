"""A frame folder of ``ssrtruth path`` is a render directory: ``trace`` and ``compare`` read the path's shared
cubemap beside it, and the frame's report page gets a camera-path section with the frame's temporal metrics
beside the path's (the numbers of ``metrics.csv`` and ``path.json``)."""

from __future__ import annotations

import csv
import json
import shutil

import pytest

from ssrtruth.exceptions import InputError
from ssrtruth.jobs import compare_directory, trace_directory
from ssrtruth.metrics import Report
from ssrtruth.temporal.job import run_path

pytestmark = [pytest.mark.mitsuba, pytest.mark.slow]

SIZE = (96, 64)


@pytest.fixture(scope="module")
def path_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("frame-report") / "out"
    run_path("mirror-sphere", frames=3, orbit=6.0, size=SIZE, cubemap_size=8, output=folder, progress=False,
             video=False)
    return folder


def _csv_rows(folder, frame):
    with open(folder / "metrics.csv", newline="") as handle:
        return {row["method"]: row for row in csv.DictReader(handle) if int(row["frame"]) == frame}


def _close(mine, theirs: str):
    if theirs == "":
        return mine is None
    return mine is not None and abs(mine - float(theirs)) <= 1e-12 * max(1.0, abs(float(theirs)))


def test_a_frame_folder_traces_and_compares_with_the_paths_cubemap(path_folder, tmp_path):
    frame = tmp_path / "frame-0002"
    shutil.copytree(path_folder / "frame-0002", frame)
    for name in ("cubemap.exr", "metrics.csv", "path.json", "manifest.json"):
        shutil.copy2(path_folder / name, tmp_path / name)
    # No cubemap.exr of its own: trace reads ../cubemap.exr (frame 1's camera in its header, not compared).
    assert not (frame / "cubemap.exr").exists()
    trace_directory(frame, method="dda")
    html, report = compare_directory(frame, perceptual=False)
    assert set(report.methods) == {"screen", "view", "dda"}
    path = report.path
    assert (path["kind"], path["frame"], path["frames"], path["time"]) == ("orbit", 2, 3, 1.0)
    assert path["fallback"] == "pccm" and path["note"] is None
    assert path["page"] is None  # no path.html copied beside this frame
    assert path["previous"] is None and path["next"] is None  # nor the other frames
    # The path's methods only (dda was traced here, not along the path), with metrics.csv's numbers.
    rows = _csv_rows(path_folder, 2)
    assert set(path["methods"]) == set(rows) == {"screen", "view"}
    summary = json.loads((path_folder / "path.json").read_text())["summary"]
    for method, entry in path["methods"].items():
        row = rows[method]
        assert entry["compared"] == int(row["compared"]) > 0
        for name in ("flip_rate", "steady_flip_rate", "class_flip_rate", "hit_jump_rate", "correct_share_of_visible"):
            assert _close(entry[name], row[name]), (method, name)
            assert entry["over_path"][name] == summary[method][name]
        assert _close(entry["temporal_error"]["ssr+pccm"], row["temporal_error_ssr_pccm"])
        assert entry["over_path"]["temporal_error"] == summary[method]["temporal_error"]
    # report.json holds it and reads it back; the page shows it.
    document = json.loads((frame / "report.json").read_text())
    assert Report.from_dict(document).path == path
    page = html.read_text()
    assert "Camera path" in page and "Frame 2 of 3" in page
    flip = path["methods"]["screen"]["flip_rate"]
    assert f"{100 * flip:.1f} %" in page


def test_the_report_links_the_path_page_and_the_frames_beside_it(path_folder):
    _, report = compare_directory(path_folder / "frame-0001", perceptual=False)
    path = report.path
    assert path["page"] == "../path.html" and path["previous"] is None and path["next"] == "../frame-0002/"
    # Frame 1 has no frame before it: its rates are empty in metrics.csv and on the page.
    assert all(entry["flip_rate"] is None for entry in path["methods"].values())
    assert "Frame 1 has no frame before it" in (path_folder / "frame-0001" / "report.html").read_text()
    _, report = compare_directory(path_folder / "frame-0003", perceptual=False)
    assert report.path["previous"] == "../frame-0002/" and report.path["next"] is None


def test_a_frame_folder_without_its_path_says_so(path_folder, tmp_path):
    alone = tmp_path / "frame-0002"
    shutil.copytree(path_folder / "frame-0002", alone)
    # Away from its path there is no cubemap: the error names the file the render directory lacks.
    with pytest.raises(InputError, match=r"frame-0002/cubemap\.exr"):
        compare_directory(alone, perceptual=False)
    # With a cubemap but without the path's tables: the report says why it has no temporal metrics.
    shutil.copy2(path_folder / "cubemap.exr", tmp_path / "cubemap.exr")
    _, report = compare_directory(alone, perceptual=False)
    assert report.path["methods"] == {} and "metrics.csv and path.json are not beside" in report.path["note"]


def test_a_shared_cubemap_of_another_render_or_path_is_refused(path_folder, tmp_path):
    from ssrtruth.jobs import render_directory

    frame = tmp_path / "frame-0002"
    shutil.copytree(path_folder / "frame-0002", frame)
    # A render's cubemap beside a path frame: not a path's.
    render_directory(tmp_path / "other", "cornell-mirror", size=SIZE, cubemap_size=8)
    shutil.copy2(tmp_path / "other" / "cubemap.exr", tmp_path / "cubemap.exr")
    with pytest.raises(InputError, match=r"cubemap\.exr: is not a path's \(its header has no path entry\)"):
        compare_directory(frame, perceptual=False)
    # Another path's (2 frames, not 3): refused, naming both.
    run_path("mirror-sphere", frames=2, orbit=6.0, size=SIZE, cubemap_size=8, output=tmp_path / "short",
             progress=False, video=False, billboards="none")
    shutil.copy2(tmp_path / "short" / "cubemap.exr", tmp_path / "cubemap.exr")
    with pytest.raises(InputError, match=r"cubemap\.exr: belongs to another path \(orbit, 2 frames\) than "
                                         r".*frame-0002/gbuffer\.exr \(orbit, 3 frames\)"):
        compare_directory(frame, perceptual=False)
    assert not (frame / "report.json").exists()  # nothing written
    # A folder with a stray frame.json but a render's G-buffer: not a path frame.
    stray = tmp_path / "stray" / "render"
    render_directory(stray, "cornell-mirror", size=SIZE, cubemap_size=8)
    shutil.move(stray / "cubemap.exr", stray.parent / "cubemap.exr")
    (stray / "frame.json").write_text("{}")
    with pytest.raises(InputError, match=r"holds frame\.json, but its gbuffer\.exr is not a path frame's"):
        trace_directory(stray, method="screen")


def test_compare_from_inside_a_frame_folder_and_without_readable_tables(path_folder, tmp_path, monkeypatch):
    root = tmp_path / "copy"
    shutil.copytree(path_folder, root)
    # "." inside the frame folder: its parent is the path's folder, as for frame-0002 from outside.
    monkeypatch.chdir(root / "frame-0002")
    _, report = compare_directory(".", perceptual=False)
    assert report.path["note"] is None and set(report.path["methods"]) == {"screen", "view"}
    # A broken metrics.csv: the report says so, it does not fail.
    table = (root / "metrics.csv").read_text().splitlines()
    header, rows = table[0].split(","), [line.split(",") for line in table[1:]]
    column = header.index("compared")
    for row in rows:
        row[column] = "abc"
    (root / "metrics.csv").write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    _, report = compare_directory(".", perceptual=False)
    assert report.path["methods"] == {} and "could not be read (ValueError" in report.path["note"]
    # A frame number the table does not hold.
    (root / "metrics.csv").write_text(",".join(header) + "\n")
    _, report = compare_directory(".", perceptual=False)
    assert report.path["note"] == "the path's metrics.csv has no row of frame 2"
    # Another path's path.json: not read.
    document = json.loads((root / "path.json").read_text())
    document["path"]["frames"] = 7
    (root / "path.json").write_text(json.dumps(document))
    _, report = compare_directory(".", perceptual=False)
    assert report.path["note"].startswith("the path.json beside it is another path's (orbit, 7 frames")


@pytest.mark.parametrize(("text", "value"), [("", None), ("3", 3), ("3.0", 3.0), ("0.25", 0.25), ("1e-05", 1e-05),
                                             ("2E+00", 2.0)])
def test_metrics_csv_cells_read_as_written(text, value):
    from ssrtruth.temporal.files import _csv_number

    read = _csv_number(text)
    assert read == value and type(read) is type(value)


def test_a_path_without_fallback_names_ssr_alone_in_the_frame_report(tmp_path):
    folder = tmp_path / "none"
    run_path("mirror-sphere", frames=2, orbit=6.0, size=SIZE, cubemap_size=8, output=folder, progress=False,
             video=False, billboards="none", fallback="none")
    html, report = compare_directory(folder / "frame-0002", perceptual=False)
    assert report.path["fallback"] == "none" and report.path["variant"] == "ssr"
    entry = report.path["methods"]["screen"]
    assert entry["temporal_error"]["ssr"] is not None
    assert "temporal error SSR</th>" in html.read_text()


def test_the_paths_billboards_are_captured_once_and_score_every_frames_bbr(path_folder, tmp_path):
    # They face the cubemap's probe, which the camera does not move: one billboards.exr beside the frames,
    # and a frame's report scores its BBR variants with it, to the number metrics.csv holds for that frame.
    from ssrtruth.exr import load_billboards

    boards, _ = load_billboards(path_folder / "billboards.exr")
    settings = json.loads((path_folder / "path.json").read_text())["settings"]
    assert settings["billboards"] == {"shapes": list(boards.shapes), "resolution": boards.resolution}
    assert len(boards.shapes) > 0 and not list(path_folder.glob("frame-*/billboards.exr"))
    _, report = compare_directory(path_folder / "frame-0002", perceptual=False)
    assert report.billboards.shapes == list(boards.shapes)
    rows = _csv_rows(path_folder, 2)
    for method in ("screen", "view"):
        errors = report.methods[method].reflection_error
        for variant in ("ssr+bbr", "bbr", "cm"):
            assert _close(errors[variant].all.mae, rows[method][f"error_{variant.replace('+', '_')}"]), variant
        assert errors["bbr"].all.mae != errors["cm"].all.mae  # the billboards change what BBR shows
    # Without billboards the BBR variants are CM's, and --fallback bbr is accepted either way.
    bare = tmp_path / "bare"
    run_path("mirror-sphere", frames=2, orbit=6.0, size=SIZE, cubemap_size=8, output=bare, progress=False,
             video=False, billboards="none", fallback="bbr")
    assert not (bare / "billboards.exr").exists()
    row = _csv_rows(bare, 2)["screen"]
    assert row["error_bbr"] == row["error_cm"] and row["error_ssr_bbr"] == row["error_ssr_cm"]
