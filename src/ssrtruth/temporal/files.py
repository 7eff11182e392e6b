"""The files of ``ssrtruth path``: per-frame EXRs and previews, ``path.json``, the metrics table, plots,
the video and ``path.html``.

Per frame (``frame-NNNN/``, numbered from 1): ``gbuffer.exr`` (the layers of
a render's, plus the motion vectors as engines store them for TAA: ``motion.X``
/ ``motion.Y``, current minus previous screen position in pixels, and
``disoccluded.A``), ``truth.exr`` (the layers of a render), each method's
``ssr-<method>.exr`` with its previews (as ``ssrtruth trace`` writes them),
``composite.png`` (the truth's) and ``frame.json``; with accumulation, one
``accumulated-<method>.exr`` per method (:data:`ACCUMULATED_FILE`). Previews of
every frame share frame 1's exposure, so the pictures do not flicker by
themselves.

The motion layers are an optional group of :class:`ssrtruth.buffers.GBuffer`
(``MOTION_LAYERS``): G-buffers without them (``render``, ``raster``) load as
before.
"""

from __future__ import annotations

import base64
import csv
import io
import json
from pathlib import Path

import numpy as np

__all__ = ["FRAME_FILES", "ACCUMULATED_FILE", "write_frame", "video_panel", "write_path_files", "metrics_table",
           "encode_video", "VideoWriter", "frame_report_context", "FRAME_REPORT_RATES"]

#: What every frame folder holds besides the traces' files (``ssrtruth.outputs.trace_files``).
FRAME_FILES = {
    "gbuffer.exr": "the frame's G-buffer (the layers of a render's gbuffer.exr) and its motion vectors: "
                   "motion.X, motion.Y: current minus previous screen position, pixels (x right, y down); "
                   "disoccluded.A: the previous frame did not see the point (frame 1: zero motion, none)",
    "truth.exr": "the frame's mirror truth (the layers of a render's truth.exr)",
    "composite.png": "the truth's composite, at frame 1's exposure",
    "frame.json": "the frame's number, time and camera",
}

#: With accumulation, per method: the file name pattern and what it holds.
ACCUMULATED_FILE = ("accumulated-{method}.exr",
                    "accumulated.RGB: the accumulated SSR colour; confidence.A: its confidence; history.I: frames "
                    "in each pixel's history; reset.A: the history started over this frame (depth_rejected.A: by "
                    "the depth test); reflection.RGB and composite.RGB: the fallback's variant built from it")

#: Largest width of one video panel in pixels (three panels side by side, one row per method).
VIDEO_PANEL_WIDTH = 320
#: Frames per second of the video.
VIDEO_FPS = 12


def write_frame(folder: Path, gbuffer, truth, motion, traces: dict, resolved: dict, *, metadata: dict,
                exposure: float, fallback: str, accumulated: dict | None = None) -> list[Path]:
    """Write one frame's files into ``folder`` (created), all or nothing.

    ``accumulated`` maps an accumulated variant's name (``screen-accumulated``) to its
    :class:`~ssrtruth.temporal.accumulate.Accumulated` and :class:`~ssrtruth.fallback.Resolved`
    (:data:`ACCUMULATED_FILE`).
    """
    from ..atomic import OutputSet
    import dataclasses

    from ..exr import common_attributes, save_gbuffer, save_truth, write_exr
    from ..images import save_png, tonemap
    from ..outputs import render_metadata, write_trace

    folder.mkdir()
    meta = render_metadata(gbuffer, truth, metadata)
    meta["preview_exposure"] = exposure  # one exposure for the whole path
    with OutputSet(folder, command="path", manifest=False) as out:
        moving = dataclasses.replace(gbuffer, motion=motion.vector, disoccluded=motion.disoccluded)
        save_gbuffer(out.path("gbuffer.exr"), moving, metadata=dict(meta, motion_sign="current minus previous",
                                                                     motion_units="pixels"))
        save_truth(out.path("truth.exr"), truth, gbuffer.camera, metadata=meta, shape_names=gbuffer.shape_names)
        save_png(out.path("composite.png"), tonemap(truth.composite, exposure=exposure))
        for method, result in traces.items():
            write_trace(folder, gbuffer, result, resolved[method], fallback=fallback, metadata=meta, out=out)
        names = []
        for name, (done, mixed) in (accumulated or {}).items():
            from ..vocabulary import variant_with_fallback
            from .accumulate import ACCUMULATED_SUFFIX

            variant = variant_with_fallback(fallback).name
            method = name[:-len(ACCUMULATED_SUFFIX)] if name.endswith(ACCUMULATED_SUFFIX) else name
            names.append(ACCUMULATED_FILE[0].format(method=method))
            channels = {"accumulated": np.ascontiguousarray(done.trace.color, dtype=np.float32),
                        "confidence.A": np.ascontiguousarray(done.trace.confidence, dtype=np.float32),
                        "history.I": done.history.length.astype(np.uint32),
                        "reset.A": done.reset.astype(np.float32),
                        "depth_rejected.A": done.depth_rejected.astype(np.float32),
                        "reflection": np.ascontiguousarray(mixed.reflection[variant], dtype=np.float32),
                        "composite": np.ascontiguousarray(mixed.composite[variant], dtype=np.float32)}
            write_exr(out.path(names[-1]), channels,
                      common_attributes(gbuffer.camera, "accumulated", dict(meta, method=method, variant=variant)))
        frame = {"frame": meta["path"]["frame"], "time": meta["path"]["time"], "kind": meta["path"]["kind"],
                 "camera": gbuffer.camera.to_dict(), "files": sorted(FRAME_FILES) + names}
        out.path("frame.json").write_text(json.dumps(frame, indent=1) + "\n")
    return out.written


def _downscaled(image: np.ndarray, *, nearest: bool) -> np.ndarray:
    from PIL import Image

    height, width = image.shape[:2]
    if width <= VIDEO_PANEL_WIDTH:
        return image
    size = (VIDEO_PANEL_WIDTH, max(1, round(height * VIDEO_PANEL_WIDTH / width)))
    method = Image.Resampling.NEAREST if nearest else Image.Resampling.BOX
    return np.asarray(Image.fromarray(image).resize(size, method))


def video_panel(truth, state, resolved: dict, *, exposure: float, fallback: str) -> np.ndarray:
    """One video frame: truth composite | the method's composite (``fallback``'s variant) | class map,
    one row per method; (rows * h, 3 * w, 3) uint8, panels at most :data:`VIDEO_PANEL_WIDTH` wide."""
    from ..figures import class_map_image
    from ..images import to_uint8, tonemap
    from ..vocabulary import variant_with_fallback

    variant = variant_with_fallback(fallback).name
    shown_truth = _downscaled(to_uint8(tonemap(truth.composite, exposure=exposure)), nearest=False)
    rows = []
    for method, frame in state.methods.items():
        composite = _downscaled(to_uint8(tonemap(resolved[method].composite[variant], exposure=exposure)),
                                nearest=False)
        classes = _downscaled(class_map_image(frame.code), nearest=True)
        rows.append(np.concatenate([shown_truth, composite, classes], axis=1))
    return np.concatenate(rows, axis=0)


class VideoWriter:
    """A video written frame by frame as the frames are made, so the path's memory does not grow with its
    length: ``path.mp4`` through imageio-ffmpeg (H.264) where installed, else ``path.gif`` (Pillow's GIF
    encoder, one frame at a time, each with its own palette).

    Parameters
    ----------
    folder : Path
        Where the file is written (the path's staging folder; :func:`write_path_files` publishes it).
    fps : int
        Frames per second.
    """

    def __init__(self, folder: Path, *, fps: int = VIDEO_FPS):
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401  (the encoder; without it, the GIF)
        except ImportError:
            imageio = None
        self.fps = fps
        self.frames = 0
        self._imageio = imageio
        self.path = Path(folder) / ("path.mp4" if imageio is not None else "path.gif")
        self._writer = None  # opened with the first frame, which fixes the size
        self._handle = None
        self._shape = None

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame; every frame must have the first one's size."""
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if self._shape is None:
            self._shape = frame.shape
            self._open(frame)
        elif frame.shape != self._shape:
            raise ValueError(f"frame: shape {frame.shape} differs from the first frame's {self._shape}")
        if self._imageio is not None:
            # H.264 in yuv420p needs even sides: pad by a black row/column rather than let imageio resize.
            height, width = frame.shape[:2]
            self._writer.append_data(np.pad(frame, ((0, height % 2), (0, width % 2), (0, 0))))
        else:
            from PIL import GifImagePlugin, Image

            picture = Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE)
            for chunk in GifImagePlugin.getdata(picture, duration=round(1000 / self.fps), include_color_table=True):
                self._handle.write(chunk)
            self._handle.flush()
        self.frames += 1

    def _open(self, frame: np.ndarray) -> None:
        if self._imageio is not None:
            self._writer = self._imageio.get_writer(self.path, format="FFMPEG", fps=self.fps, codec="libx264",
                                                    macro_block_size=1, pixelformat="yuv420p",
                                                    ffmpeg_log_level="error")
            return
        from PIL import GifImagePlugin, Image

        self._handle = open(self.path, "wb")
        # The logical screen and the loop extension; every frame brings its own palette.
        first = Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE)
        header, _ = GifImagePlugin.getheader(first, info={"loop": 0})
        for chunk in header:
            self._handle.write(chunk)

    def close(self) -> Path | None:
        """Finish the file; returns its path (None where no frame was added)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._handle is not None:
            self._handle.write(b";")  # the GIF trailer
            self._handle.close()
            self._handle = None
        return self.path if self.frames else None


def encode_video(frames, out, *, fps: int = VIDEO_FPS) -> Path:
    """Write ``frames`` (an iterable of uint8 (H, W, 3), one size) as ``path.mp4`` (imageio-ffmpeg) or
    ``path.gif`` into the publication ``out`` through :class:`VideoWriter`; returns the final name."""
    import os
    import tempfile

    with tempfile.TemporaryDirectory(dir=out.directory, prefix=".path-video.") as folder:
        writer = VideoWriter(Path(folder), fps=fps)
        try:
            for frame in frames:
                writer.append(frame)
        finally:
            written = writer.close()
        if written is None:
            raise ValueError("frames: no frame to encode")
        os.replace(written, out.path(written.name))
    return out.directory / written.name


def metrics_table(rows: list) -> tuple[list[str], list[dict]]:
    """Columns (in first-seen order) and one flat dict per frame and method."""
    flat = [row.to_row() for row in rows]
    columns = list(dict.fromkeys(key for row in flat for key in row))
    return columns, flat


def _plot_metrics(rows: list, summary: dict, *, variant: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .metrics import FrameMetrics  # noqa: F401  (the rows' type)

    shown = [("flip_rate", "outcome flip rate"), (f"temporal_error:{variant}", f"temporal error ({variant})"),
             ("hit_jump_rate", "hit jump rate"), ("correct_share_of_visible", "correct share of visible"),
             (f"error:{variant}", f"reflection error ({variant})"),
             (f"fresh_error:{variant}", f"error on fresh pixels ({variant})")]
    figure, axes = plt.subplots(2, 3, figsize=(13, 6), constrained_layout=True)
    for axis, (key, label) in zip(axes.ravel(), shown):
        for method in summary:
            mine = [r for r in rows if r.method == method]
            if ":" in key:  # a dict of variants
                name, chosen = key.split(":", 1)
                values = [getattr(r, name).get(chosen) for r in mine]
            else:
                values = [getattr(r, key) for r in mine]
            x = [r.frame for r, v in zip(mine, values) if v is not None]
            y = [v for v in values if v is not None]
            # An accumulated variant dashed beside its per-frame method.
            axis.plot(x, y, marker="o", markersize=3, label=method,
                      linestyle="--" if summary[method].get("accumulated_of") else "-")
        axis.set_title(label)
        axis.set_xlabel("frame")
        axis.grid(alpha=0.3)
    axes[0, 0].legend()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def _plot_distance(rows: list, summary: dict, max_steps) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for method, entry in summary.items():
        points = entry.get("distance_dependence", {}).get("points", [])
        if points:
            axis.plot([d for d, _ in points], [s for _, s in points], marker="o", markersize=3, label=method)
    axis.set_xlabel("camera distance to the point the view looks at (scene units)")
    axis.set_ylabel("correct share of visible pixels")
    axis.set_title(f"distance dependence (step budget {max_steps})")
    axis.grid(alpha=0.3)
    axis.legend()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _html(camera_path, rows, summary, settings, *, pictures: dict, video: str | None,
          frame_folders: bool = False) -> str:
    import jinja2

    environment = jinja2.Environment(loader=jinja2.PackageLoader("ssrtruth", "templates"), autoescape=True,
                                     trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)

    def number(value, fmt=".4f"):
        return "\u2013" if value is None else format(value, fmt)

    def percent(value):
        return "\u2013" if value is None else f"{100 * value:.2f} %"

    environment.filters.update(number=number, percent=percent)
    from ..vocabulary import VARIANTS

    columns, flat = metrics_table(rows)
    return environment.get_template("path.html.j2").render(
        path=camera_path.to_dict(), summary=summary, settings=settings, pictures=pictures, video=video,
        columns=columns, rows=flat, ssr_variants=[name for name, v in VARIANTS.items() if v.uses_ssr],
        frame_folders=frame_folders)


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_path_files(out, camera_path, rows: list, summary: dict, settings: dict, *, video: Path | None,
                     cubemap: Path, billboards: Path | None = None, frames_written: bool = True) -> list[Path]:
    """Write the path's top-level files into the publication ``out`` (see :data:`ssrtruth.temporal.job.PATH_FILES`).

    ``video``, ``cubemap`` and ``billboards`` (where it exists) are files already made in the staging folder
    (:class:`VideoWriter`'s, the cubemap's and the billboards'), moved into the publication; ``frames_written`` False lists no frame folders in ``path.json``.

    Returns
    -------
    list of Path
        Their final names.
    """
    import os

    from ..outputs import versions
    from ..vocabulary import variant_with_fallback

    first = len(out.planned)
    frames = [f"frame-{i + 1:04d}" for i in range(len(camera_path))] if frames_written else []
    document = {"path": camera_path.to_dict(), "settings": settings, "summary": summary,
                "motion_vectors": {"file": "frame-NNNN/gbuffer.exr", "layers": ["motion.X", "motion.Y",
                                                                                  "disoccluded.A"],
                                   "sign": "current minus previous screen position", "units": "pixels, x right, "
                                   "y down"},
                "frames": frames, "versions": versions()}
    out.path("path.json").write_text(json.dumps(document, indent=1, default=_json_default) + "\n")
    columns, flat = metrics_table(rows)
    with open(out.path("metrics.csv"), "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(flat)
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        pyarrow = None
    if pyarrow is not None:
        pyarrow.parquet.write_table(pyarrow.Table.from_pylist(flat), out.path("metrics.parquet"))
    variant = variant_with_fallback(settings["fallback"]).name
    pictures = {}
    png = _plot_metrics(rows, summary, variant=variant)
    out.path("metrics.png").write_bytes(png)
    pictures["metrics over the path"] = _data_uri(png)
    if camera_path.kind == "dolly":
        png = _plot_distance(rows, summary, settings["params"].get("max_steps"))
        out.path("distance.png").write_bytes(png)
        pictures["distance dependence"] = _data_uri(png)
    shown = None
    if video is not None and video.is_file():
        os.replace(video, out.path(video.name))
        shown = video.name
    if cubemap.is_file():
        os.replace(cubemap, out.path("cubemap.exr"))
    if billboards is not None and billboards.is_file():
        os.replace(billboards, out.path("billboards.exr"))
    out.path("path.html").write_text(_html(camera_path, rows, summary, settings, pictures=pictures, video=shown,
                                           frame_folders=frames_written))
    return out.planned[first:]


#: The temporal metrics a frame's report shows (metrics.csv's columns; the temporal error per variant besides).
FRAME_REPORT_RATES = ("flip_rate", "steady_flip_rate", "class_flip_rate", "hit_jump_rate")


def _csv_number(text: str | None):
    """A metrics.csv cell: None where empty, an int where written as one ("3"), else a float ("0.25", "1e-05")."""
    if text is None or text == "":
        return None
    value = float(text)
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


#: How a path's kind reads in a sentence ("frame 2 of 24 of an orbit").
PATH_KIND_WORDS = {"orbit": "an orbit", "dolly": "a dolly", "pan": "a pan", "keys": "a keyframed path"}


def frame_report_context(directory: Path, path_meta: dict, *, scene=None, view=None) -> dict:
    """The ``path`` entry of a path frame's report (``ssrtruth compare frame-NNNN``): where the frame lies on
    its path and its temporal metrics beside the path's, read from the path's ``metrics.csv`` and
    ``path.json`` beside the frame folder.

    Parameters
    ----------
    directory : Path
        The frame folder.
    path_meta : dict
        The ``path`` entry of its ``gbuffer.exr`` header (``kind``, ``frame``, ``frames``, ``time``).
    scene, view : str, optional
        Its header's scene and view: a ``path.json`` of another scene, view, kind or length is not read.

    Returns
    -------
    dict
        ``kind``, ``kind_words``, ``frame``, ``frames``, ``time``; ``page``, ``previous``, ``next`` (links
        relative to the report: the path's page, the neighbouring frames' reports where written, else their
        folders; None where absent); ``fallback`` and ``variant`` (the path's fallback and its SSR variant);
        ``methods``: per method this frame's ``compared`` pixels, :data:`FRAME_REPORT_RATES`,
        ``correct_share_of_visible`` and ``temporal_error`` per variant (None on frame 1: no previous frame),
        ``over_path`` the same from ``path.json``'s summary; ``note``: why there are no metrics (None where
        there are). A table that cannot be read gives a ``note``, not an error: the report is the frame's.
    """
    from ..vocabulary import VARIANTS, variant_with_fallback

    def whole(value):
        return int(value) if isinstance(value, (int, float)) and float(value).is_integer() else None

    frame, frames = whole(path_meta.get("frame")), whole(path_meta.get("frames"))
    kind = path_meta.get("kind")
    root = directory.absolute().parent  # absolute: the parent of "." is not "."

    def sibling(index):
        if frame is None or frames is None or not 1 <= index <= frames:
            return None
        folder = root / f"frame-{index:04d}"
        if (folder / "report.html").is_file():
            return f"../{folder.name}/report.html"
        return f"../{folder.name}/" if folder.is_dir() else None

    context = {"kind": kind, "kind_words": PATH_KIND_WORDS.get(kind, f"a {kind}"), "frame": frame,
               "frames": frames, "time": path_meta.get("time"),
               "page": "../path.html" if (root / "path.html").is_file() else None,
               "previous": sibling((frame or 0) - 1), "next": sibling((frame or 0) + 1), "fallback": None,
               "variant": None, "methods": {}, "note": None}
    table, document = root / "metrics.csv", root / "path.json"
    if frame is None or frames is None:
        context["note"] = "its gbuffer.exr header's path entry has no frame number"
        return context
    if not (table.is_file() and document.is_file()):
        context["note"] = "the path's metrics.csv and path.json are not beside this frame folder"
        return context
    try:
        summary = json.loads(document.read_text())
        settings = summary.get("settings") if isinstance(summary, dict) else None
        described = summary.get("path") if isinstance(summary, dict) else None
        if not isinstance(settings, dict) or not isinstance(described, dict):
            raise ValueError("no settings or path entry")
        other = (described.get("kind") != kind or described.get("frames") != frames
                 or (scene is not None and settings.get("scene") != scene)
                 or (view is not None and settings.get("view") != view))
        if other:
            context["note"] = (f"the path.json beside it is another path's ({described.get('kind')}, "
                               f"{described.get('frames')} frames, {settings.get('scene')}/{settings.get('view')})")
            return context
        fallback = settings.get("fallback")
        context["fallback"] = fallback
        context["variant"] = variant_with_fallback(fallback).name if fallback in ("none", "cm", "pccm", "bbr") else None
        totals = summary.get("summary") if isinstance(summary.get("summary"), dict) else {}
        with open(table, newline="") as handle:
            rows = [row for row in csv.DictReader(handle) if _csv_number(row.get("frame")) == frame]
        for row in rows:
            method = row["method"]
            entry = {"compared": _csv_number(row.get("compared")),
                     "correct_share_of_visible": _csv_number(row.get("correct_share_of_visible"))}
            entry.update({name: _csv_number(row.get(name)) for name in FRAME_REPORT_RATES})
            entry["temporal_error"] = {v: _csv_number(row.get(f"temporal_error_{v.replace('+', '_')}"))
                                       for v in VARIANTS}
            total = totals.get(method) if isinstance(totals.get(method), dict) else {}
            entry["over_path"] = {name: total.get(name) for name in ("compared", "correct_share_of_visible",
                                                                      *FRAME_REPORT_RATES)}
            entry["over_path"]["temporal_error"] = dict(total.get("temporal_error") or {})
            context["methods"][method] = entry
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        context["methods"] = {}
        context["note"] = f"the path's metrics.csv or path.json could not be read ({type(exc).__name__}: {exc})"
        return context
    if not rows:
        context["note"] = f"the path's metrics.csv has no row of frame {frame}"
    return context
