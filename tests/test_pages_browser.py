"""The pages of ``ssrtruth path`` (``path.html``) and ``ssrtruth sweep-report`` (``sweep-report.html``) in a
real browser (headless Chromium, :mod:`browser_support`): each loads without a console error, asks for
nothing but the files beside it, decodes every picture, and shows the tables the run wrote. The path's
video plays: Chromium decodes the MP4 that imageio-ffmpeg encoded (or the GIF where no encoder is)."""

from __future__ import annotations

import csv
import shutil
import textwrap
import urllib.parse
from pathlib import Path

import pytest

from browser_support import (BROWSER_MARKS, external_requests, severe_console_entries,
                             undecoded_images)

pytestmark = [pytest.mark.mitsuba, *BROWSER_MARKS]

#: Small frames: the page, not the numbers, is under test.
SIZE = (96, 64)
FRAMES = 3


@pytest.fixture(scope="module")
def path_page(tmp_path_factory):
    """An orbit of mirror-sphere with its video, as ``ssrtruth path`` publishes it."""
    from ssrtruth.temporal.job import run_path

    folder = tmp_path_factory.mktemp("browser-path") / "out"
    run_path("mirror-sphere", frames=FRAMES, orbit=6.0, size=SIZE, cubemap_size=8, output=folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def sweep_page(tmp_path_factory):
    """A 4-case sweep of mirror-sphere and its page, as ``ssrtruth sweep`` and ``sweep-report`` write them."""
    from ssrtruth import sweep

    folder = tmp_path_factory.mktemp("browser-sweep")
    spec = sweep.parse_spec(textwrap.dedent(f"""\
        [sweep]
        methods = ["screen", "view"]
        sizes = ["{SIZE[0]}x{SIZE[1]}"]
        cubemap_size = 8

        [[scenes]]
        scene = "mirror-sphere"
        views = ["front"]

        [grid]
        thickness = [0.1, 0.4]
        """))
    result = sweep.run_sweep(spec, folder / "out", quiet=True)
    assert result.summary["ok"] == 4
    return sweep.write_sweep_report(folder / "out")


def _load(browser, page):
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get(page.as_uri())
    WebDriverWait(browser, 30).until(lambda b: b.execute_script("return document.readyState") == "complete")


def test_the_path_page_loads_shows_its_tables_and_plays_its_video(browser, path_page):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    page = path_page / "path.html"
    _load(browser, page)
    assert severe_console_entries(browser) == []
    assert undecoded_images(browser) == []
    # Only the video beside the page is fetched: the plots are inline.
    videos = [p.name for p in path_page.iterdir() if p.suffix in (".mp4", ".gif")]
    assert len(videos) == 1
    fetched = external_requests(browser)
    assert all(url.startswith(path_page.as_uri()) for url in fetched), fetched
    # The per-frame table holds metrics.csv's rows: one per frame and method.
    with open(path_page / "metrics.csv", newline="") as handle:
        expected = list(csv.DictReader(handle))
    assert len(expected) == FRAMES * 2
    table = browser.execute_script(
        "const t = Array.from(document.querySelectorAll('table')).pop();"
        "return [t.querySelectorAll('tbody tr').length, Array.from(t.querySelectorAll('thead th'))"
        ".map(c => c.textContent.trim())];")
    assert table[0] == len(expected)
    assert {"frame", "method"} <= set(table[1])
    # The frame column links every frame's folder.
    links = browser.execute_script(
        "return Array.from(Array.from(document.querySelectorAll('table')).pop().querySelectorAll('tbody a'))"
        ".map(a => a.getAttribute('href'));")
    assert links == [f"frame-{int(row['frame']):04d}/" for row in expected]
    assert all((path_page / link).is_dir() for link in links)
    assert "Outcome flip rate" in browser.find_element(By.TAG_NAME, "body").text
    if videos[0].endswith(".mp4"):
        video = browser.find_element(By.TAG_NAME, "video")
        # Decoded far enough to show a frame (HAVE_CURRENT_DATA), no media error, the frames' size.
        WebDriverWait(browser, 30).until(
            lambda b: b.execute_script("return arguments[0].readyState >= 2 || arguments[0].error", video))
        state = browser.execute_script(
            "const v = arguments[0]; return [v.error && v.error.code, v.videoWidth, v.videoHeight, v.duration];",
            video)
        assert state[0] is None, f"Chromium cannot play {videos[0]}: MediaError code {state[0]}"
        assert state[1] > 0 and state[2] > 0 and state[3] > 0


def test_the_sweep_page_loads_and_shows_its_plots_and_best_settings(browser, sweep_page):
    from selenium.webdriver.common.by import By

    _load(browser, sweep_page)
    assert severe_console_entries(browser) == []
    assert external_requests(browser) == []
    assert undecoded_images(browser) == []
    images = browser.execute_script("return document.images.length")
    assert images >= 3  # the Pareto plots at least
    text = browser.find_element(By.TAG_NAME, "body").text
    assert "Best setting per method and view" in text and "mirror-sphere/front" in text


def test_a_path_frames_report_shows_its_camera_path_section(browser, path_page):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from ssrtruth.jobs import compare_directory

    html, _ = compare_directory(path_page / "frame-0002", perceptual=False)
    browser.get(html.as_uri())
    status = browser.find_element(By.CSS_SELECTOR, "#viewer .status")
    WebDriverWait(browser, 60).until(lambda _: status.get_attribute("data-state") != "loading")
    assert status.get_attribute("data-state") == "ready", status.text
    assert severe_console_entries(browser) == []
    section = browser.find_element(By.CSS_SELECTOR, "section.path")
    assert "Frame 2 of 3" in section.text
    assert len(section.find_elements(By.CSS_SELECTOR, "table tbody tr")) == 2  # screen and view
    # Its links lead to the path's page and to the frames before and after, which exist: the browser's own
    # resolution of each href, as a file path.
    targets = [Path(urllib.parse.unquote(urllib.parse.urlparse(a.get_attribute("href")).path))
               for a in section.find_elements(By.TAG_NAME, "a")]
    assert targets == [path_page / "path.html", path_page / "frame-0001", path_page / "frame-0003"]
    assert all(target.exists() for target in targets)
    browser.find_element(By.LINK_TEXT, "the path's page").click()
    WebDriverWait(browser, 30).until(lambda b: b.current_url.endswith("/path.html"))
    assert severe_console_entries(browser) == []


def test_a_video_chromium_cannot_decode_is_caught(browser, path_page, tmp_path):
    # The check of the path page's test is not vacuous: an MP4 cut after its first 200 bytes (part of its
    # header) gives a media error, MEDIA_ERR_SRC_NOT_SUPPORTED (4), not a frame (measured so by hand too).
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    if not (path_page / "path.mp4").is_file():
        pytest.skip("no MP4 encoder: the path wrote a GIF")
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("path.html", "path.mp4"):
        shutil.copy2(path_page / name, copy / name)
    data = (copy / "path.mp4").read_bytes()
    (copy / "path.mp4").write_bytes(data[:200])
    _load(browser, copy / "path.html")
    video = browser.find_element(By.TAG_NAME, "video")
    WebDriverWait(browser, 30).until(
        lambda b: b.execute_script("return arguments[0].readyState >= 2 || arguments[0].error", video))
    state = browser.execute_script("const v = arguments[0]; return [v.error && v.error.code, v.videoWidth];", video)
    assert state == [4, 0]
