"""The report page in a real browser: Debian's Chromium, headless, driven by Selenium with the system
chromedriver (never Selenium Manager, never the network).

It loads with no console error, the viewer switches what it shows, and a hovered pixel reads the class
and errors ``errors-<method>.exr`` holds there and the steps of ``ssr-<method>.exr``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from browser_support import BROWSER_MARKS, external_requests, severe_console_entries
from ssrtruth import report
from ssrtruth.vocabulary import VARIANTS

#: Small enough to render in seconds, wide enough that the viewer draws it 4x (zoom 640 // 160).
SIZE = (160, 90)
#: Significant digits the viewer shows errors with (templates/viewer.js: toPrecision(3)).
SHOWN_DIGITS = 3

pytestmark = [pytest.mark.mitsuba, *BROWSER_MARKS]


@pytest.fixture(scope="module")
def page(gt, tmp_path_factory):
    """A 2-method report written as ``ssrtruth compare`` writes it, with the traces it scored."""
    from ssrtruth import ssr
    from ssrtruth.jobs import RenderDirectory
    from ssrtruth.outputs import ground_truth_metadata, write_report

    loaded = gt.load_scene("mirror-sphere")
    gbuffer, truth, cubemap = gt.render(loaded, size=SIZE, cubemap_size=8)
    traces = {method: (ssr.trace(gbuffer, method=method), {"blend": "fade", "blur": 0.0})
              for method in ("screen", "view")}
    inputs = RenderDirectory(directory=Path("."), gbuffer=gbuffer, truth=truth, cubemap=cubemap, traces=traces,
                             metadata=ground_truth_metadata(loaded, "front", truth=truth))
    scored = report.build_report(inputs, perceptual=False)
    folder = tmp_path_factory.mktemp("browser-report")
    write_report(folder, scored)
    return {"folder": folder, "scored": scored, "traces": {m: t for m, (t, _) in traces.items()}}


def _open(browser, page):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get((page["folder"] / "report.html").as_uri())
    status = browser.find_element(By.CSS_SELECTOR, "#viewer .status")
    WebDriverWait(browser, 60).until(lambda _: status.get_attribute("data-state") != "loading")
    assert status.get_attribute("data-state") == "ready", status.text
    return browser.find_element(By.CSS_SELECTOR, "#viewer canvas")


def _canvas_pixel(browser, canvas, x: int, y: int) -> tuple:
    return tuple(browser.execute_script(
        "return Array.from(arguments[0].getContext('2d').getImageData(arguments[1], arguments[2], 1, 1).data)"
        ".slice(0, 3);", canvas, x, y))


def test_the_page_loads_without_console_errors(browser, page):
    _open(browser, page)
    assert severe_console_entries(browser) == []
    assert external_requests(browser) == []  # nothing outside the page was asked for


def test_the_viewer_switches_images(browser, page):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from ssrtruth.classes import class_color

    canvas = _open(browser, page)
    assert (canvas.get_attribute("data-method"), canvas.get_attribute("data-layer")) == ("screen", "truth")
    assert canvas.get_attribute("data-drawn") == "yes"
    classes = page["scored"].results["screen"][1].code
    rows, columns = np.nonzero(classes)
    y, x = int(rows[len(rows) // 2]), int(columns[len(columns) // 2])
    before = _canvas_pixel(browser, canvas, x, y)
    browser.find_element(By.XPATH, "//div[@id='viewer']//button[text()='classes']").click()
    assert canvas.get_attribute("data-layer") == "classes"
    # The class map's colour is drawn at the render's pixel, not the truth's.
    assert _canvas_pixel(browser, canvas, x, y) == class_color(int(classes[y, x])) != before
    # Keys flip too: right arrow to the next layer (error of SSR), down arrow to the next method.
    browser.find_element(By.ID, "viewer").send_keys(Keys.ARROW_RIGHT, Keys.ARROW_DOWN)
    assert (canvas.get_attribute("data-method"), canvas.get_attribute("data-layer")) == ("view", "error:ssr")
    pressed = browser.find_elements(By.CSS_SELECTOR, "#viewer button[aria-pressed='true']")
    assert sorted(b.text for b in pressed) == ["error of SSR", "view"]


def _hover(browser, canvas, x: int, y: int) -> dict:
    """Move the mouse over pixel (x, y) of the canvas; the readout's fields."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    box = browser.execute_script("const b = arguments[0].getBoundingClientRect(); return [b.width, b.height];",
                                 canvas)
    scale_x, scale_y = box[0] / canvas.get_property("width"), box[1] / canvas.get_property("height")
    # Selenium 4 offsets are from the element's centre.
    ActionChains(browser).move_to_element_with_offset(
        canvas, int((x + 0.5) * scale_x - box[0] / 2), int((y + 0.5) * scale_y - box[1] / 2)).perform()
    fields = {}
    for node in browser.find_elements(By.CSS_SELECTOR, "#viewer [data-field]"):
        name = node.get_attribute("data-field")
        variant = node.get_attribute("data-variant")
        fields[f"{name}:{variant}" if variant else name] = node.text
    return fields


def _pixel_text(point) -> str:
    return f"({int(point[0])}, {int(point[1])})"


def test_a_hovered_pixel_shows_what_the_exrs_hold(browser, page):
    from ssrtruth import exr
    from ssrtruth.figures import class_name

    canvas = _open(browser, page)
    channels, _ = exr.read_exr(page["folder"] / "errors-screen.exr")
    code = channels["class.I"]
    trace = page["traces"]["screen"]
    scored = page["scored"]
    camera = scored.gbuffer.camera
    # One pixel of each class present (first in row-major order), and a non-reflective one.
    picked = [tuple(int(v) for v in np.argwhere(code == c)[0]) for c in np.unique(code)]
    assert len(picked) >= 3
    for row, column in picked:
        fields = _hover(browser, canvas, column, row)
        assert fields["pixel"] == f"({column}, {row})"
        assert fields["class"] == class_name(int(code[row, column]))
        if code[row, column] == 0:
            assert fields["steps"] == fields["ssr-hit"] == "\u2013"
            continue
        assert fields["steps"] == str(int(trace.steps[row, column]))
        hit = trace.hit_pixel[row, column]
        assert fields["ssr-hit"] == (_pixel_text(np.floor(hit)) if trace.hit[row, column] else "no hit")
        truth_pixel = camera.view_to_pixel(scored.truth.hit_position[row, column].astype(np.float64))
        on_screen = (scored.truth.hit[row, column] and np.all(np.isfinite(truth_pixel))
                     and 0 <= truth_pixel[0] < camera.width and 0 <= truth_pixel[1] < camera.height
                     and truth_pixel[2] <= 1.0)
        assert fields["truth-hit"] == (_pixel_text(np.floor(truth_pixel)) if on_screen else "not on screen")
        for name, variant in VARIANTS.items():
            expected = float(channels[f"error-{variant.file_suffix}.Y"][row, column])
            shown = float(fields[f"error:{name}"])
            # Half a unit of the last shown digit, plus the page's 12-bit rounding (viewer.ERROR_SIGNIFICANT_BITS).
            unit = 10.0 ** (math.floor(math.log10(abs(expected))) - SHOWN_DIGITS + 1) if expected else 0.0
            assert shown == pytest.approx(expected, abs=0.5 * unit + abs(expected) * 2.0 ** -12 + 1e-30), name
