"""SSR methods, their parameters, and the exact algorithm each one runs.

This text is the specification that the Dr.Jit kernels
(:mod:`ssrtruth.kernels`), the GLSL pass (``raster/shaders/ssr_fragment.glsl``)
and the plain numpy references used by the tests implement; they must agree
step for step. The methods themselves are registered in
:data:`ssrtruth.vocabulary.METHODS`.

Common set-up, for every reflective pixel ``(i, j)`` of the G-buffer
--------------------------------------------------------------------
``P = position[i, j]`` and ``N = normal[i, j]`` (view space), ``V = P / |P|``,
``R = V - 2 (N . V) N`` (unit). The ray is ``X(t) = P + t R`` for
``0 <= t <= L`` with ``L = max_distance``, shortened when the ray comes towards
the camera (``R.z > 0``) so that its end stays in front of the near plane:
``L = min(L, (-near_clip_margin * near - P.z) / R.z)`` where
``near_clip_margin = 1.01``. ``E = X(L)``. A pixel whose ray has ``L <= 0``
gets no hit and 0 steps.

Depth of the scene at pixel ``(r, c)``: ``scene = linear_depth[r, c]`` (metres,
``-z``) for ``depth="linear"``; ``scene = depth[r, c]`` (window depth) for
``depth="ndc"``. Depth of the ray at a point with view ``z``: ``-z``, or
``camera.window_depth(z)`` for ``"ndc"``. ``delta = ray - scene``; the ray is
*behind* the surface when ``delta >= 0``. Background pixels (``valid`` False)
have scene depth ``+inf``: they never occlude and are never hit. A sample at screen point ``(x, y)``
(pixels) reads pixel ``(floor(y), floor(x))``; it is *off-screen* when
``x < 0 or x >= W or y < 0 or y >= H``.

``screen`` — screen-space sampling (the thesis's "SSR"), one pixel a step
--------------------------------------------------------------------------
Project ``P`` and ``E`` with ``camera.project``: ``(x0, y0)``, ``(x1, y1)``
and ``k0 = 1 / -P.z``, ``k1 = 1 / -E.z``. Along the screen segment, with
parameter ``s`` in [0, 1]: ``x = x0 + s (x1 - x0)``, ``y = y0 + s (y1 - y0)``,
``k = k0 + s (k1 - k0)`` (1/z is linear in screen space: perspective-correct),
ray linear depth ``1 / k``; the view-space point is
``(P k0 + s (E k1 - P k0)) / k``. ``D = max(|x1 - x0|, |y1 - y0|, 1e-6)`` and
``ds = 1 / D``: each step advances one pixel along the major axis. March
sample ``k`` sits at ``s = (k + SCREEN_PHASE) ds`` with ``SCREEN_PHASE = 1/3``:
starting from a pixel centre, whole steps land on pixel centres and the first
bisection midpoints on pixel borders, where float32 and float64 round to
different pixels; a third of a pixel keeps every sample away from borders.

``view`` — view-space sampling (the thesis's "VSA"), a fixed metric step
-----------------------------------------------------------------------
Steps of ``view_step`` metres: sample ``s`` (in metres, ``0 < s <= L``) is the
point ``X(s)``, projected with ``camera.project``; ``ds = view_step``; the
march ends when ``s > L``.

The march (both methods; one state machine)
-------------------------------------------
::

    k = 0 (march steps), b = 0 (refinement steps), hit = False, front = True
    loop:
        k += 1; s = (k + phase) ds                             # phase: SCREEN_PHASE (screen), 0 (view)
        if k > max_steps: stop (no hit, reason budget)
        if s > s_end: stop (no hit, reason end)                # s_end = 1 (screen) or L (view)
        sample s; if off-screen: stop (no hit, reason offscreen)
        if delta(s) < 0 or near_origin(s): front = True; continue   # in front of the surface
        if not front: continue                                  # still behind the same surface
        if delta(s) >= 0:                                       # crossed behind the surface
            front = False
            lo, hi, delta_hi = s - ds, s, delta(s)
            repeat binary_steps times:
                b += 1; mid = (lo + hi) / 2; sample mid
                if off-screen(mid) or delta(mid) >= 0: hi, delta_hi = mid, delta(mid)   # off-screen: delta = +inf
                else: lo = mid
            if delta_hi <= thickness: hit at s_hit = hi; stop (reason hit)
            # else: the ray passed behind something thicker than `thickness`:
            # march on from s, refining again only after it is back in front
    if no hit and not front: reason thickness   # ended behind a rejected surface: passed behind everything
    if no hit: k -= 1                           # the last step only found the end; it read no depth

A ray with ``L <= 0`` ends at once: 0 steps, reason ``end``. The reasons are
:class:`ssrtruth.vocabulary.EndReason`; the report splits SSR's ``none`` by
them. ``k`` and ``b`` count depth-buffer samples: the march's and the
refinement's.

``near_origin(s)``: the march sample's screen point lies less than
``min_hit_distance`` pixels from the origin's screen point ``(x0, y0)`` (for
``view`` too: ``camera.project(P)``). Such samples count as in front, so a
ray does not hit the surface it starts from (AMD FidelityFX SSSR rejects hits
within 2 px of the origin). Refinement samples are not tested for it.

A hit reports: the screen point at ``s_hit`` (float pixels), its view-space
point on the ray, the pixel ``(floor(y), floor(x))`` whose colour is fetched,
``k`` and ``b``. ``delta`` in ``"ndc"`` mode is in window-depth units while
``thickness`` keeps its value: as in the thesis, a constant threshold on
non-linear depth is far too loose at a distance and too tight near the camera.

Confidence (for the ``fade`` blend): 0 without a hit, else
``min(1, e / (edge_fade * min(W, H)))`` where ``e = min(x, W - x, y, H - y)`` is
the hit's distance to the nearest screen edge in pixels (the thesis's edge
fade); ``edge_fade = 0`` gives 1 for every hit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from .exceptions import InputError

__all__ = ["SSRParams", "DEPTH_MODES", "NEAR_CLIP_MARGIN", "SCREEN_PHASE"]

DEPTH_MODES = ("linear", "ndc")
NEAR_CLIP_MARGIN = 1.01
SCREEN_PHASE = 1.0 / 3.0


@dataclass(frozen=True)
class SSRParams:
    """Parameters of the SSR marches (engine-like defaults).

    Attributes
    ----------
    max_steps : int or None
        Most march steps per ray (pixels for ``screen``, ``view_step``s for
        ``view``). Default ``None``: ``max(W, H)``, the thesis's budget (every
        pixel of a screen-space ray tested at most once, so the budget never
        ends a ``screen`` ray on screen). Engines use 64-96 coarser steps; a
        fixed budget of one-pixel steps binds at high resolutions (512 left 55 %
        of atrium's rays unfinished at 1920x1080).
    binary_steps : int
        Refinement steps once the ray is behind the depth buffer (O3DE uses 16,
        the thesis halves the step until the threshold is met). Default 8.
    thickness : float
        Largest ``ray - scene`` depth difference accepted as a hit, in metres of
        linear depth (window-depth units with ``depth="ndc"``). Default 0.2
        (Godot's depth_tolerance; Bevy 0.25, Filament 0.1).
    view_step : float or None
        Step of the ``view`` method in metres; ``None``: ``far / 256`` of the
        camera, i.e. derived from the scene's extent (the camera's far plane is
        clipped to it).
    max_distance : float or None
        Longest ray in metres; ``None``: the camera's far distance.
    depth : {"linear", "ndc"}
        Compare linear depth (perspective-correct) or raw window depth (the
        thesis's line artefacts).
    edge_fade : float
        Width of the screen-edge fade of the confidence, as a fraction of
        ``min(W, H)``; 0 disables it. Default 0.1.
    min_hit_distance : float
        March samples nearer than this many pixels to the ray's origin never
        start a hit (self-intersection guard, FidelityFX's 2 px). Default 2.
    """

    max_steps: int | None = None
    binary_steps: int = 8
    thickness: float = 0.2
    view_step: float | None = None
    max_distance: float | None = None
    depth: str = "linear"
    edge_fade: float = 0.1
    min_hit_distance: float = 2.0

    def __post_init__(self):
        def bad(name, value, rule):
            raise InputError.for_parameter(name, value, rule)

        for name, low, high in (("max_steps", 1, 1 << 20), ("binary_steps", 0, 64)):
            value = getattr(self, name)
            if value is None and name == "max_steps":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                bad(name, value, f"must be an integer between {low} and {high}")
        if not (self.thickness >= 0 and self.thickness < float("inf")):
            bad("thickness", self.thickness, "must be a finite number >= 0")
        for name in ("view_step", "max_distance"):
            value = getattr(self, name)
            if value is not None and not (0 < value < float("inf")):
                bad(name, value, "must be a finite number > 0")
        if self.depth not in DEPTH_MODES:
            bad("depth", self.depth, f"must be one of {', '.join(DEPTH_MODES)}")
        if not 0 <= self.edge_fade <= 0.5:
            bad("edge_fade", self.edge_fade, "must be between 0 and 0.5")
        if not 0 <= self.min_hit_distance < float("inf"):
            bad("min_hit_distance", self.min_hit_distance, "must be a finite number >= 0")

    def resolved(self, camera) -> "SSRParams":
        """The parameters with ``None`` defaults filled in from ``camera``."""
        return replace(self, max_steps=self.max_steps or max(camera.width, camera.height),
                       view_step=self.view_step or camera.far / 256.0,
                       max_distance=self.max_distance or camera.far)

    def to_dict(self) -> dict:
        return asdict(self)
