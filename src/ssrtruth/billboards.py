"""Billboard reflections (BBR), the thesis's fourth technique (its section 2.5): selected objects
replaced by textured, depth-carrying quads (impostors) that reflected rays are intersected with.

Everything here is pure numpy (layer 2): the selection rule over the shapes' bounding boxes, the
quad that faces the cubemap probe (:func:`quad_facing`), the :class:`Billboards` arrays and the
lookup (:func:`lookup`) of world-space rays against them. The capture itself (Mitsuba: the
object's radiance, coverage and depth per texel) is :func:`ssrtruth.gt.billboards.capture_billboards`;
the variants ``ssr+bbr`` and ``bbr`` are built by :func:`ssrtruth.fallback.resolve_variants`.

A billboard is a rectangle through the centre of the object's bounding box, perpendicular to
the direction from that centre to the probe, just large enough to hold the box's orthographic
projection onto it. Its ``N x N`` texels hold, for the object alone, the radiance seen along the
quad's normal (the one shading function, as the cubemap's texels), the coverage (``alpha``, 1
where the object is there) and the signed distance of that surface point from the quad's plane
along the normal (``offset``, positive towards the probe). A quad is two-sided, as the thesis's
quads: a ray crossing it from behind sees the same texture.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field

import numpy as np

from .exceptions import InputError

__all__ = ["Billboards", "BillboardParams", "Quad", "DEFAULT_COUNT", "DEFAULT_RESOLUTION", "ROOM_SIZED", "NEAR",
           "select_billboards", "default_billboards", "quad_facing", "texel_centres", "lookup", "bbr_layer"]

#: How many shapes the default selection takes.
DEFAULT_COUNT = 8
#: Texels along each side of a billboard by default.
DEFAULT_RESOLUTION = 128
#: A shape is room-sized (a wall, a floor, a vault) when its bounding box's diagonal is at least this
#: share of the reflective shapes' bounding-box diagonal; the default selection leaves it out.
ROOM_SIZED = 0.5
#: A shape is near the reflective ones when its bounding box is within this share of their joint
#: bounding-box diagonal from a reflective shape's box.
NEAR = 0.2


@dataclass(frozen=True)
class BillboardParams:
    """Options of the lookup.

    Attributes
    ----------
    alpha_threshold : float
        A texel covers its quad where its alpha is at least this (0 < a <= 1; the alpha test).
    """

    alpha_threshold: float = 0.5

    def __post_init__(self):
        a = self.alpha_threshold
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not (0 < a <= 1):
            raise InputError.for_parameter("alpha_threshold", a, "must be a number in (0, 1]")


@dataclass(frozen=True)
class Quad:
    """A billboard's rectangle in world space: ``centre + a half_u u + b half_v v`` for a, b in [-1, 1].

    ``normal`` points towards the probe; ``u``, ``v``, ``normal`` are orthonormal and right-handed
    (``u x v = normal``); ``depth`` is the box's half-extent along ``normal`` (every texel's offset
    lies within +-depth).
    """

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    half_u: float
    half_v: float
    depth: float


def quad_facing(box_min, box_max, probe) -> Quad:
    """The quad through the box's centre, perpendicular to the direction to ``probe``, covering the box.

    ``v`` is the world ``+Y`` axis made orthogonal to the normal (``+Z`` where the normal is within
    about 0.6 degrees of ``+-Y``), so billboards stand upright as engines' impostors do. The half
    sizes are the largest projections of the box's corners onto ``u`` and ``v``: the box's
    orthographic projection along the normal lies inside the quad.

    Parameters
    ----------
    box_min, box_max, probe : (3,) array_like, world space.
    """
    lo, hi = np.asarray(box_min, np.float64).reshape(3), np.asarray(box_max, np.float64).reshape(3)
    centre = (lo + hi) / 2
    towards = np.asarray(probe, np.float64).reshape(3) - centre
    length = float(np.linalg.norm(towards))
    normal = towards / length if length > 1e-9 * max(1.0, float(np.linalg.norm(hi - lo))) else np.array([0, 0, 1.0])
    up = np.array([0.0, 1.0, 0.0]) if abs(normal[1]) < 0.99995 else np.array([0.0, 0.0, 1.0])
    v = up - normal * float(up @ normal)
    v /= np.linalg.norm(v)
    u = np.cross(v, normal)  # u x v = normal
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    # A flat box (a banner) still gets a texel's worth of size: a zero half-size would divide by 0.
    floor = 1e-6 * max(1.0, float(np.linalg.norm(hi - lo)))
    return Quad(centre=centre, u=u, v=v, normal=normal, half_u=max(float(np.abs(corners @ u).max()), floor),
                half_v=max(float(np.abs(corners @ v).max()), floor), depth=float(np.abs(corners @ normal).max()))


def texel_centres(quad: Quad, resolution: int) -> np.ndarray:
    """World-space centres of the quad's texels, (N, N, 3) float64: row 0 at ``+v`` (the top), column 0 at ``-u``."""
    s = (np.arange(resolution) + 0.5) / resolution * 2 - 1
    a, b = s[None, :], -s[:, None]
    return (quad.centre + (a * quad.half_u)[..., None] * quad.u + (b * quad.half_v)[..., None] * quad.v)


@dataclass(eq=False)
class Billboards:
    """The captured billboards of a view: one quad and one ``N x N`` texture each.

    Attributes
    ----------
    shapes : tuple of str
        The captured shapes' names (K of them).
    centre, u, v, normal : (K, 3) float64
        Each quad's frame (:class:`Quad`), world space.
    half_size : (K, 2) float64
        ``half_u, half_v`` in metres.
    depth : (K,) float64
        Each box's half-extent along its normal.
    color : (K, N, N, 3) float32
        Linear radiance of the object seen along the normal (0 where not covered).
    alpha : (K, N, N) float32
        Coverage, 0 or 1 (one ray per texel, at its centre).
    offset : (K, N, N) float32
        Signed distance of the covered surface from the quad's plane along the normal (metres,
        positive towards the probe; 0 where not covered).
    probe : (3,) float64
        The point the quads face (the cubemap's probe).
    """

    shapes: tuple
    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    half_size: np.ndarray
    depth: np.ndarray
    color: np.ndarray
    alpha: np.ndarray
    offset: np.ndarray
    probe: np.ndarray = field(default_factory=lambda: np.zeros(3))

    KIND = "billboards"

    def __post_init__(self):
        self.shapes = tuple(str(s) for s in self.shapes)
        k = len(self.shapes)
        for name in ("centre", "u", "v", "normal"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(k, 3))
        self.half_size = np.asarray(self.half_size, dtype=np.float64).reshape(k, 2)
        self.depth = np.asarray(self.depth, dtype=np.float64).reshape(k)
        self.color = np.asarray(self.color, dtype=np.float32)
        self.alpha = np.asarray(self.alpha, dtype=np.float32)
        self.offset = np.asarray(self.offset, dtype=np.float32)
        self.probe = np.asarray(self.probe, dtype=np.float64).reshape(3)
        if k == 0:
            raise ValueError("Billboards: no shapes (pass None for a view without billboards)")
        if self.color.ndim != 4 or self.color.shape[0] != k or self.color.shape[1] != self.color.shape[2] \
                or self.color.shape[3] != 3:
            raise ValueError(f"Billboards.color: shape {self.color.shape}, expected ({k}, N, N, 3)")
        if self.alpha.shape != self.color.shape[:3] or self.offset.shape != self.color.shape[:3]:
            raise ValueError(f"Billboards.alpha/offset: shapes {self.alpha.shape}/{self.offset.shape}, expected "
                             f"{self.color.shape[:3]}")
        if not (np.all(np.isfinite(self.half_size)) and np.all(self.half_size > 0)):
            raise ValueError("Billboards.half_size: must be finite and > 0")

    @property
    def resolution(self) -> int:
        return int(self.color.shape[1])

    def __len__(self) -> int:
        return len(self.shapes)

    def quad(self, k: int) -> Quad:
        return Quad(centre=self.centre[k], u=self.u[k], v=self.v[k], normal=self.normal[k],
                    half_u=float(self.half_size[k, 0]), half_v=float(self.half_size[k, 1]), depth=float(self.depth[k]))

    def quads_json(self) -> list:
        """Every quad's geometry as plain lists (the EXR header's ``quads``)."""
        return [{"shape": name, "centre": self.centre[k].tolist(), "u": self.u[k].tolist(), "v": self.v[k].tolist(),
                 "normal": self.normal[k].tolist(), "half_size": self.half_size[k].tolist(),
                 "depth": float(self.depth[k])} for k, name in enumerate(self.shapes)]


def _box_gap(lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """Euclidean distance between axis-aligned boxes (0 where they touch or overlap); (K,) for (K, 3) a, (3,) b."""
    gap = np.maximum(0.0, np.maximum(lo_b - hi_a, lo_a - hi_b))
    return np.sqrt(np.sum(gap * gap, axis=-1))


def default_billboards(names, box_min, box_max, reflective, *, probe=None, count: int = DEFAULT_COUNT) -> list[str]:
    """The default selection: up to ``count`` objects near the reflective shapes, the largest seen from the probe first.

    Rule: leave out the reflective shapes, empty boxes and the room-sized shapes (bounding-box
    diagonal at least :data:`ROOM_SIZED` of the reflective shapes' joint bounding-box diagonal:
    walls, floors, ceilings, vaults, long arcades); keep those whose box lies within
    :data:`NEAR` of that diagonal from a reflective shape's box (objects standing on or just above
    a mirror); rank them by their angular size seen from ``probe`` (box diagonal over the distance
    from the probe to the box's centre: what fills most of the reflections first), ties by name;
    take the first ``count``.

    Parameters
    ----------
    names : sequence of str
        Shape names (K).
    box_min, box_max : (K, 3) array_like
        World-space bounding boxes.
    reflective : (K,) array_like of bool
    probe : (3,) array_like, optional
        The cubemap's probe; default: the centre of the reflective shapes' joint box.

    Returns
    -------
    list of str, in rank order (empty without a reflective shape).
    """
    names = list(names)
    lo, hi = np.asarray(box_min, np.float64).reshape(-1, 3), np.asarray(box_max, np.float64).reshape(-1, 3)
    reflective = np.asarray(reflective, bool).reshape(-1)
    if not (len(names) == lo.shape[0] == hi.shape[0] == reflective.shape[0]):
        raise ValueError("default_billboards: names, boxes and reflective flags differ in length")
    if not reflective.any():
        return []
    r_lo, r_hi = lo[reflective].min(axis=0), hi[reflective].max(axis=0)
    span = float(np.linalg.norm(r_hi - r_lo))
    probe = (r_lo + r_hi) / 2 if probe is None else np.asarray(probe, np.float64).reshape(3)
    diagonal = np.linalg.norm(hi - lo, axis=1)
    with np.errstate(invalid="ignore"):
        gap = np.min([_box_gap(lo, hi, lo[i], hi[i]) for i in np.flatnonzero(reflective)], axis=0)
    size = diagonal / np.maximum(np.linalg.norm((lo + hi) / 2 - probe, axis=1), 1e-9)
    candidates = [i for i in range(len(names))
                  if not reflective[i] and np.all(np.isfinite(lo[i])) and np.all(np.isfinite(hi[i]))
                  and 0 < diagonal[i] < ROOM_SIZED * span and gap[i] <= NEAR * span]
    candidates.sort(key=lambda i: (-round(float(size[i]), 9), names[i]))
    return [names[i] for i in candidates[:count]]


def select_billboards(patterns, names, box_min, box_max, reflective, *, probe=None,
                      count: int = DEFAULT_COUNT) -> list[str]:
    """The shapes to capture as billboards.

    Parameters
    ----------
    patterns : None, str or sequence of str
        None: :func:`default_billboards`. ``"none"``: no billboards. Otherwise shape names or
        ``fnmatch`` globs (a comma-separated string or a sequence of them), matched against
        ``names``; each must match at least one non-reflective shape.
    names, box_min, box_max, reflective, probe
        As :func:`default_billboards`.

    Returns
    -------
    list of str
        In scene order for patterns, in rank order for the default.

    Raises
    ------
    InputError
        (parameter ``billboards``) a pattern matching no non-reflective shape.
    """
    if patterns is None:
        return default_billboards(names, box_min, box_max, reflective, probe=probe, count=count)
    if isinstance(patterns, str):
        patterns = [patterns]
    flat = [p.strip() for item in patterns for p in str(item).split(",") if p.strip()]
    if not flat:
        raise InputError.for_parameter("billboards", ",".join(map(str, patterns)),
                                       "give shape names or globs, or none")
    if flat == ["none"]:
        return []
    reflective = np.asarray(reflective, bool).reshape(-1)
    chosen = set()
    for pattern in flat:
        matched = {n for n, r in zip(names, reflective) if fnmatch.fnmatchcase(n, pattern) and not r}
        if not matched:
            problem = "matches no non-reflective shape of the scene"
            if any(fnmatch.fnmatchcase(n, pattern) for n in names):
                problem = "matches reflective shapes only (a mirror cannot be its own billboard)"
            raise InputError.for_parameter("billboards", pattern, problem)
        chosen |= matched
    return [n for n in names if n in chosen]


def lookup(positions: np.ndarray, directions: np.ndarray, billboards: Billboards, *,
           params: BillboardParams | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intersect world-space rays with every billboard: alpha test, nearest hit wins.

    Each ray ``positions + t directions`` (t > 0) meets each quad's plane once; the texel under that
    point (nearest texel) must pass the alpha test. Among the quads a ray passes, the hit with the
    smallest *surface* distance ``t + offset / (d . normal)`` wins: the texel's depth offset puts
    the object's surface in front of or behind its quad, so overlapping quads are ordered by where
    their objects are, not by where their planes are.

    Parameters
    ----------
    positions, directions : (N, 3) array_like
        World space; directions unit length.
    billboards : Billboards
    params : BillboardParams, optional

    Returns
    -------
    color : (N, 3) float32
        The winning texel's radiance (0 without a hit).
    hit : (N,) bool
    distance : (N,) float64
        The winning hit's surface distance along the ray (inf without a hit).
    index : (N,) int32
        Which billboard won (-1 without a hit).
    """
    params = params or BillboardParams()
    x = np.asarray(positions, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    n_rays, res = x.shape[0], billboards.resolution
    best = np.full(n_rays, np.inf)
    index = np.full(n_rays, -1, dtype=np.int32)
    color = np.zeros((n_rays, 3), dtype=np.float32)
    flat_color = billboards.color.reshape(len(billboards), res * res, 3)
    flat_alpha = billboards.alpha.reshape(len(billboards), res * res)
    flat_offset = billboards.offset.reshape(len(billboards), res * res).astype(np.float64)
    for k in range(len(billboards)):
        c, u, v, n = billboards.centre[k], billboards.u[k], billboards.v[k], billboards.normal[k]
        hu, hv = billboards.half_size[k]
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((c - x) @ n) / denom
        # Rays from on (or within float noise of) the plane itself do not hit it.
        ok = np.isfinite(t) & (t > 1e-6 * max(hu, hv, 1.0))
        rows = np.flatnonzero(ok)
        if rows.size == 0:
            continue
        p = x[rows] + t[rows, None] * d[rows] - c
        a, b = (p @ u) / hu, (p @ v) / hv
        inside = (np.abs(a) <= 1) & (np.abs(b) <= 1)
        rows, a, b = rows[inside], a[inside], b[inside]
        col = np.clip(np.floor((a + 1) / 2 * res).astype(np.int64), 0, res - 1)
        row = np.clip(np.floor((1 - b) / 2 * res).astype(np.int64), 0, res - 1)
        texel = row * res + col
        covered = flat_alpha[k, texel] >= params.alpha_threshold
        rows, texel = rows[covered], texel[covered]
        surface = t[rows] + flat_offset[k, texel] / denom[rows]
        # The offset would put the captured surface behind the ray's origin (the origin between the quad's
        # plane and its object, e.g. a mirror under an object seen from its far side): order that hit by its
        # plane crossing instead, so it cannot win over hits in front, and keep it (an impostor is flat).
        surface = np.where(surface > 0, surface, t[rows])
        nearer = surface < best[rows]
        rows, texel, surface = rows[nearer], texel[nearer], surface[nearer]
        best[rows] = surface
        index[rows] = k
        color[rows] = flat_color[k, texel]
    return color, index >= 0, best, index


def bbr_layer(positions: np.ndarray, directions: np.ndarray, behind: np.ndarray, billboards: Billboards | None, *,
              params: BillboardParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """BBR then ``behind`` (the cubemap's colour of the same rays): (N, 3) float32 colour and (N,) bool BBR hit.

    Without billboards (None) the layer is ``behind`` itself and no ray hits.
    """
    behind = np.asarray(behind, dtype=np.float32)
    if billboards is None:
        return behind, np.zeros(behind.shape[0], dtype=bool)
    color, hit, _, _ = lookup(positions, directions, billboards, params=params)
    return np.where(hit[:, None], color, behind).astype(np.float32), hit
