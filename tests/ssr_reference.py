"""Plain-numpy references of the SSR marches and the PCCM lookup direction.

Written from the specification in :mod:`ssrtruth.ssr_params` only (never from
:mod:`ssrtruth.ssr`), one Python loop per ray, in float64, so that the tests can
check the Dr.Jit kernels pixel for pixel. Where the specification leaves a
choice open, the choice taken is marked ``# reading:``. Every reference follows
``thickness_mode`` and ``layers`` ("Per-pixel thickness and a second depth
layer"); with the defaults those rules change nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ssrtruth.ssr_params import NEAR_CLIP_MARGIN, SCREEN_PHASE
from ssrtruth.vocabulary import EndReason

#: The methods this reference implements (the thesis's two marches).
METHODS = ("screen", "view")

__all__ = ["reference_trace", "reference_pccm_direction", "ReferenceRay", "empty_result", "reference_rays",
           "record_hit", "record_second", "occluding_depth", "reference_thickness", "reference_second"]

#: The outputs of every reference: name -> (trailing shape, dtype, value where there is no hit).
_OUTPUTS = {
    "hit": ((), bool, False),
    "hit_pixel": ((2,), np.float64, np.nan),
    "hit_position": ((3,), np.float64, 0.0),
    "march_steps": ((), np.int64, 0),
    "refine_steps": ((), np.int64, 0),
    "color": ((3,), np.float64, 0.0),
    "confidence": ((), np.float64, 0.0),
    "end_reason": ((), np.int64, int(EndReason.NOT_TRACED)),
    "second": ((), bool, False),  # the hit is on the second depth layer (layers=2)
}


def empty_result(height: int, width: int) -> dict:
    """The outputs of :func:`reference_trace` for an image none of whose pixels is traced."""
    return {name: np.full((height, width, *shape), fill, dtype=dtype) for name, (shape, dtype, fill) in _OUTPUTS.items()}


def occluding_depth(gbuffer, depth: str) -> list:
    """The depth the marches compare with, float64 nested lists [row][column]:
    window depth (``"ndc"``) or linear depth, +inf on background (it never occludes)."""
    scene = np.asarray(gbuffer.depth if depth == "ndc" else gbuffer.linear_depth, dtype=np.float64)
    return np.where(np.asarray(gbuffer.valid, dtype=bool), scene, np.inf).tolist()


def _compared(camera, linear, depth: str):
    """Linear depths (+inf: none) as the marches compare them: linear, or window depth with ``"ndc"``."""
    linear = np.asarray(linear, dtype=np.float64)
    if depth == "linear":
        return linear
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        window = np.asarray(camera.window_depth(-linear), dtype=np.float64)
    return np.where(np.isfinite(linear), window, np.inf)


def reference_thickness(gbuffer, params) -> list:
    """Each pixel's thickness ``T`` [row][column] (float64 nested lists): the constant, or with
    ``thickness_mode="backface"`` the pixel's own ``back_depth - depth`` (the constant where there is none)."""
    if params.thickness_mode == "constant":
        return np.full(gbuffer.valid.shape, float(params.thickness)).tolist()
    scene = np.asarray(gbuffer.linear_depth if params.depth == "linear" else gbuffer.depth, dtype=np.float64)
    back = _compared(gbuffer.camera, gbuffer.back_depth, params.depth)
    usable = np.asarray(gbuffer.valid, dtype=bool) & np.isfinite(gbuffer.back_depth)
    with np.errstate(invalid="ignore"):
        own = np.maximum(back - scene, 0.0)
    return np.where(usable, own, float(params.thickness)).tolist()


def reference_second(gbuffer, params) -> list | None:
    """The second layer's compared depth [row][column] (+inf where none), None with ``layers=1``."""
    if params.layers == 1:
        return None
    second = np.where(gbuffer.second_valid, gbuffer.second_depth, np.inf)
    return _compared(gbuffer.camera, second, params.depth).tolist()


@dataclass(frozen=True)
class ReferenceRay:
    """One pixel's mirror ray, float64 (:func:`reference_rays`): origin ``P`` and unit
    direction ``R`` (3,), length ``L``, end ``E = P + L R``, the screen points of both
    ends ``(x0, y0)``, ``(x1, y1)`` and their ``k = 1 / -z``."""

    P: np.ndarray
    R: np.ndarray
    L: float
    E: np.ndarray
    x0: float
    y0: float
    x1: float
    y1: float
    k0: float
    k1: float


def reference_rays(gbuffer, params, end_reason: np.ndarray):
    """The specification's set-up, pixel by pixel: yields ``(i, j, ray)`` for every
    reflective pixel whose ray is usable (``L > 0``) and writes ``END`` into
    ``end_reason[i, j]`` for the others (they end at once: no hit, 0 steps).

    ``params`` must be resolved for ``gbuffer.camera``.
    """
    camera = gbuffer.camera
    near = float(camera.near)
    position = np.asarray(gbuffer.position, dtype=np.float64)
    normal = np.asarray(gbuffer.normal, dtype=np.float64)
    for i, j in zip(*np.nonzero(np.asarray(gbuffer.reflective, dtype=bool))):
        P = position[i, j]
        N = normal[i, j]
        V = P / np.linalg.norm(P)
        R = V - 2.0 * np.dot(N, V) * N
        # reading: "(unit)" means R is normalised after the reflection (N is
        # used as stored; |N| = 1 up to float32 rounding).
        R = R / np.linalg.norm(R)
        L = float(params.max_distance)
        if R[2] > 0.0:
            L = min(L, (-NEAR_CLIP_MARGIN * near - P[2]) / R[2])
        if not L > 0.0:
            end_reason[i, j] = EndReason.END
            continue
        E = P + L * R
        x0, y0, _ = camera.project(*P)
        x1, y1, _ = camera.project(*E)
        yield i, j, ReferenceRay(P=P, R=R, L=L, E=E, x0=x0, y0=y0, x1=x1, y1=y1, k0=1.0 / -P[2], k1=1.0 / -E[2])


def record_hit(out: dict, i, j, x: float, y: float, position, gbuffer, params, *, pixel=None) -> None:
    """Write a hit at screen point ``(x, y)`` and view-space ``position`` into the
    outputs ``out`` at pixel ``(i, j)``: the colour of pixel ``pixel`` (row, column;
    default ``(floor(y), floor(x))``) and the edge-fade confidence."""
    height, width = gbuffer.height, gbuffer.width
    if pixel is None:
        pixel = (math.floor(y), math.floor(x))
    out["hit"][i, j] = True
    out["hit_pixel"][i, j] = (x, y)
    out["hit_position"][i, j] = position
    out["color"][i, j] = np.asarray(gbuffer.color[pixel], dtype=np.float64)
    if params.edge_fade == 0:
        out["confidence"][i, j] = 1.0
    else:
        e = min(x, width - x, y, height - y)
        out["confidence"][i, j] = min(1.0, max(0.0, e / (params.edge_fade * min(width, height))))


def record_second(out: dict, i, j, pixel, gbuffer) -> None:
    """Mark the hit at ``(i, j)`` (recorded by :func:`record_hit`) as one on the second layer: it fetches
    ``second_color`` at ``pixel`` (row, column)."""
    out["second"][i, j] = True
    out["color"][i, j] = np.asarray(gbuffer.second_color[pixel], dtype=np.float64)


def _march(sample, ds, s_end, scene, thickness_at, second, width, height, params, origin, phase=0.0):
    """The specification's state machine for one ray.

    ``sample(s)`` returns ``(x, y, ray_depth)``; ``thickness_at`` is
    :func:`reference_thickness`, ``second`` :func:`reference_second`. Returns
    ``(k, b, s_hit, reason, on_second)``: march and refinement samples,
    ``s_hit`` (None without a hit), the :class:`~ssrtruth.vocabulary.EndReason`
    and whether the hit is on the second layer.
    """
    max_steps, binary_steps = params.max_steps, params.binary_steps

    def pixel(s):
        # (row, column, ray depth) at s, or None where s is off-screen.
        x, y, ray = sample(s)
        # reading: a non-finite screen point counts as off-screen (cannot occur
        # for a ray whose segment stays in front of the camera).
        if not (0.0 <= x < width and 0.0 <= y < height):
            return None
        return math.floor(y), math.floor(x), ray

    def probe(s):
        # delta at s, or None where s is off-screen.
        at = pixel(s)
        return None if at is None else at[2] - scene[at[0]][at[1]]

    def second_hit(s):
        # behind layer 1 at s and within layer 2's slab (the constant thickness) there
        if second is None:
            return False
        r, c, ray = pixel(s)
        return 0.0 <= ray - second[r][c] <= params.thickness

    k = b = 0
    front = True
    while True:
        k += 1
        s = (k + phase) * ds
        # The three ends, tested in the specification's order: a step past the
        # budget is BUDGET even where it would also be past s_end or off-screen.
        if k > max_steps:
            reason = EndReason.BUDGET
            break
        if s > s_end:
            reason = EndReason.END
            break
        delta = probe(s)
        if delta is None:
            reason = EndReason.OFFSCREEN
            break
        x, y, _ = sample(s)
        near_origin = math.hypot(x - origin[0], y - origin[1]) < params.min_hit_distance
        if delta < 0.0 or near_origin:
            front = True  # in front of the surface (or too near the origin to start a hit)
            continue
        if not front:
            # still behind the surface that a rejected search found: only layer 2 can hit here
            if second_hit(s):
                return k, b, s, EndReason.HIT, True
            continue
        # crossed behind the surface
        front = False
        lo, hi, delta_hi = s - ds, s, delta
        for _ in range(binary_steps):
            b += 1
            mid = (lo + hi) / 2.0
            delta_mid = probe(mid)
            if delta_mid is None:
                # off-screen counts as behind, with delta = +inf (so a search
                # that ends there is rejected); it can only happen by rounding,
                # the screen segment between lo and hi being on-screen
                hi, delta_hi = mid, math.inf
            elif delta_mid >= 0.0:
                hi, delta_hi = mid, delta_mid
            else:
                lo = mid
        at = pixel(hi)
        # reading: an off-screen hi (delta +inf) is rejected whatever the thickness.
        if at is not None and delta_hi <= thickness_at[at[0]][at[1]]:
            return k, b, hi, EndReason.HIT, False
        if second_hit(s):  # the refinement rejected layer 1: layer 2's slab at the sample
            return k, b, s, EndReason.HIT, True
        # thicker than the thickness: march on from s (k and b keep counting),
        # refining again only once the ray is back in front
    if not front:
        # ended, whichever way, behind the surface a rejected search found: the
        # ray passed behind everything it met since
        reason = EndReason.THICKNESS
    # the last step only found the end (budget, s_end or the screen's edge); it
    # read no depth and is not counted
    return k - 1, b, None, reason, False


def reference_trace(gbuffer, *, method, params) -> dict:
    """Run the ``screen`` or ``view`` march of the specification on every pixel.

    Parameters
    ----------
    gbuffer : ssrtruth.buffers.GBuffer
    method : {"screen", "view"}
    params : ssrtruth.ssr_params.SSRParams
        ``None`` fields are resolved from ``gbuffer.camera`` (``max_steps``:
        ``max(W, H)``).

    Returns
    -------
    dict of numpy arrays, (H, W) or (H, W, C):
        ``hit`` bool; ``hit_pixel`` (H, W, 2) float64 screen ``x, y`` of the
        hit (NaN without a hit); ``hit_position`` (H, W, 3) float64 view-space
        point on the ray at ``s_hit`` (0 without); ``march_steps`` int64 (the
        spec's ``k``: depth samples of the march, the step that only found a
        miss's end not counted, so at most ``max_steps``; 0 on non-reflective
        pixels and where ``L <= 0``); ``refine_steps`` int64 (``b``); ``color``
        (H, W, 3) float64 G-buffer colour at the fetched pixel (0 without);
        ``confidence`` float64; ``end_reason`` int64
        :class:`~ssrtruth.vocabulary.EndReason` code (``HIT`` with a hit, one
        of ``BUDGET``, ``OFFSCREEN``, ``END``, ``THICKNESS`` without; ``END``
        where ``L <= 0``; 0 = ``NOT_TRACED`` on non-reflective pixels);
        ``second`` bool, the hit is on the second layer (``layers=2``; its
        ``color`` is then ``second_color``).
    """
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {METHODS}")
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    ndc = p.depth == "ndc"
    scene = occluding_depth(gbuffer, p.depth)
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)

    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        px, py, pz = (float(v) for v in ray.P)
        rx, ry, rz = (float(v) for v in ray.R)
        L = ray.L
        if method == "screen":
            ex, ey, ez = (float(v) for v in ray.E)
            x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
            D = max(abs(x1 - x0), abs(y1 - y0), 1e-6)
            ds, s_end = 1.0 / D, 1.0

            def screen_point(s):
                return x0 + s * (x1 - x0), y0 + s * (y1 - y0), k0 + s * (k1 - k0)

            def sample(s):
                x, y, kk = screen_point(s)
                # reading: in "ndc" mode the ray's view z is -1/k (the z of
                # the interpolated view-space point, exactly).
                return x, y, (camera.window_depth(-1.0 / kk) if ndc else 1.0 / kk)

            def point(s):
                _, _, kk = screen_point(s)
                return tuple((a * k0 + s * (e * k1 - a * k0)) / kk
                             for a, e in ((px, ex), (py, ey), (pz, ez)))
        else:
            ds, s_end = float(p.view_step), L

            def point(s):
                return px + s * rx, py + s * ry, pz + s * rz

            def sample(s):
                x, y, z = point(s)
                sx, sy, _ = camera.project(x, y, z)
                return sx, sy, (camera.window_depth(z) if ndc else -z)

        origin = (ray.x0, ray.y0)
        phase = SCREEN_PHASE if method == "screen" else 0.0
        k, b, s_hit, reason, on_second = _march(sample, ds, s_end, scene, thickness_at, second, width, height, p,
                                                origin, phase)
        out["march_steps"][i, j] = k
        out["refine_steps"][i, j] = b
        out["end_reason"][i, j] = reason
        if s_hit is None:
            continue
        if method == "screen":
            hx, hy, _ = screen_point(s_hit)
        else:
            hx, hy, _ = camera.project(*point(s_hit))
        record_hit(out, i, j, hx, hy, point(s_hit), gbuffer, p)
        if on_second:
            record_second(out, i, j, (math.floor(hy), math.floor(hx)), gbuffer)
    return out


def reference_pccm_direction(position_world, direction_world, probe, box_min, box_max) -> np.ndarray:
    """Parallax-corrected cubemap lookup direction, (..., 3) float64.

    The ray ``position + t direction`` (``t >= 0``) leaves the axis-aligned box
    ``[box_min, box_max]`` at the smallest of the three slabs' far-plane ``t``;
    the result is the unit vector from ``probe`` to that exit point. Where the
    position is not inside the box (closed, with a relative tolerance of 1e-4
    of its size; points within it are clamped onto the box), or where the exit
    point is the probe itself, ``direction`` is returned unchanged (the plain
    cubemap lookup).
    All arguments broadcast against each other over their leading axes.
    """
    p = np.asarray(position_world, dtype=np.float64)
    d = np.asarray(direction_world, dtype=np.float64)
    probe = np.asarray(probe, dtype=np.float64)
    lo = np.asarray(box_min, dtype=np.float64)
    hi = np.asarray(box_max, dtype=np.float64)
    p, d, probe, lo, hi = np.broadcast_arrays(p, d, probe, lo, hi)

    # Points within a relative 1e-4 of the box's size count as inside (floors
    # that are the proxy's face come back from float32 a hair outside it) and
    # are clamped onto the box.
    slack = 1e-4 * np.max(hi - lo, axis=-1, keepdims=True)
    inside = np.all((p >= lo - slack) & (p <= hi + slack), axis=-1)
    p = np.clip(p, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        plane = np.where(d > 0, hi, lo)
        t_axis = np.where(d != 0, (plane - p) / d, np.inf)
    t_exit = np.min(t_axis, axis=-1)
    ok = inside & (t_exit >= 0) & np.isfinite(t_exit)
    t_safe = np.where(ok, t_exit, 0.0)
    exit_point = p + t_safe[..., None] * d
    v = exit_point - probe
    length = np.linalg.norm(v, axis=-1)
    ok &= length > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        corrected = v / np.where(ok, length, 1.0)[..., None]
    return np.where(ok[..., None], corrected, d)
