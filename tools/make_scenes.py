#!/usr/bin/env python3
"""Generate ssrtruth's bundled test scenes (deterministic).

Writes everything under scenes/: the Mitsuba XML files, the binary PLY meshes,
the small textures and the sky map in scenes/meshes/, and scenes/catalog.json.
Re-running it reproduces the same bytes (numpy + mitsuba only, seeded noise).

    .venv/bin/python tools/make_scenes.py

Conventions: metres, +Y up; every shape has a unique kebab-case id; only
point / spot / directional emitters light the scenes, plus one environment
(sky) that escaped reflection rays see.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
MESHES = SCENES / "meshes"

EPS = 1e-9


# --------------------------------------------------------------------------
# Mesh building
# --------------------------------------------------------------------------

def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


class Mesh:
    """Triangle soup with per-vertex normals (flat faces get their own vertices)."""

    def __init__(self):
        self.p: list = []
        self.n: list = []
        self.f: list = []

    def tri(self, a, b, c, na, nb=None, nc=None):
        a, b, c = (np.asarray(x, np.float64) for x in (a, b, c))
        na = _unit(na)
        nb = na if nb is None else _unit(nb)
        nc = na if nc is None else _unit(nc)
        fn = np.cross(b - a, c - a)
        if np.linalg.norm(fn) < 1e-10:
            return  # degenerate
        if np.dot(fn, na + nb + nc) < 0:  # wind counter-clockwise around the normal
            b, c, nb, nc = c, b, nc, nb
        k = len(self.p)
        self.p += [a, b, c]
        self.n += [na, nb, nc]
        self.f.append((k, k + 1, k + 2))

    def quad(self, a, b, c, d, n, nb=None, nc=None, nd=None):
        """Quad a-b-c-d (in order around its boundary); n = its outward normal."""
        nb = n if nb is None else nb
        nc = n if nc is None else nc
        nd = n if nd is None else nd
        self.tri(a, b, c, n, nb, nc)
        self.tri(a, c, d, n, nc, nd)

    def box(self, lo, hi, skip=()):
        """Axis-aligned box, outward flat normals. skip: faces like '-y', '+z'."""
        x0, y0, z0 = lo
        x1, y1, z1 = hi
        faces = {
            "+x": ([(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)], (1, 0, 0)),
            "-x": ([(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)], (-1, 0, 0)),
            "+y": ([(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)], (0, 1, 0)),
            "-y": ([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], (0, -1, 0)),
            "+z": ([(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], (0, 0, 1)),
            "-z": ([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)], (0, 0, -1)),
        }
        for key, (pts, n) in faces.items():
            if key not in skip:
                self.quad(*pts, n)

    def lathe(self, pieces, segments=32, center=(0.0, 0.0, 0.0)):
        """Surface of revolution about the Y axis, smooth normals.

        pieces: list of profiles [(r, y), ...]; each profile is smooth inside, the
        joins between pieces are creases. Walk the outline so that the outside is
        on the right of the direction of travel in the (r, y) plane (e.g. bottom
        axis -> out -> up the side -> in over the top), normals point outwards.
        """
        cx, cy, cz = center
        phis = [2 * math.pi * j / segments for j in range(segments + 1)]
        for prof in pieces:
            prof = np.asarray(prof, np.float64)
            m = len(prof)
            nrm = np.zeros((m, 2))
            for i in range(m):
                a = prof[max(i - 1, 0)]
                b = prof[min(i + 1, m - 1)]
                t = b - a
                nrm[i] = _unit((t[1], -t[0]))
            for i in range(m - 1):
                (r0, y0), (r1, y1) = prof[i], prof[i + 1]
                (nr0, ny0), (nr1, ny1) = nrm[i], nrm[i + 1]
                for j in range(segments):
                    c0, s0 = math.cos(phis[j]), math.sin(phis[j])
                    c1, s1 = math.cos(phis[j + 1]), math.sin(phis[j + 1])
                    p00 = (cx + r0 * c0, cy + y0, cz + r0 * s0)
                    p01 = (cx + r0 * c1, cy + y0, cz + r0 * s1)
                    p10 = (cx + r1 * c0, cy + y1, cz + r1 * s0)
                    p11 = (cx + r1 * c1, cy + y1, cz + r1 * s1)
                    n00 = (nr0 * c0, ny0, nr0 * s0)
                    n01 = (nr0 * c1, ny0, nr0 * s1)
                    n10 = (nr1 * c0, ny1, nr1 * s0)
                    n11 = (nr1 * c1, ny1, nr1 * s1)
                    self.tri(p00, p01, p11, n00, n01, n11)
                    self.tri(p00, p11, p10, n00, n11, n10)

    def extend(self, other: "Mesh"):
        k = len(self.p)
        self.p += other.p
        self.n += other.n
        self.f += [(a + k, b + k, c + k) for a, b, c in other.f]

    @property
    def triangles(self):
        return len(self.f)

    def write_ply(self, path: Path):
        P = np.asarray(self.p, np.float32)
        N = np.asarray(self.n, np.float32)
        F = np.asarray(self.f, np.int32)
        vert = np.empty(len(P), dtype=[("p", "<f4", (3,)), ("n", "<f4", (3,))])
        vert["p"] = P
        vert["n"] = N
        face = np.empty(len(F), dtype=[("c", "u1"), ("i", "<i4", (3,))])
        face["c"] = 3
        face["i"] = F
        header = (
            "ply\nformat binary_little_endian 1.0\n"
            "comment generated by tools/make_scenes.py (ssrtruth)\n"
            f"element vertex {len(P)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            "property float nx\nproperty float ny\nproperty float nz\n"
            f"element face {len(F)}\n"
            "property list uchar int vertex_indices\nend_header\n"
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(vert.tobytes())
            fh.write(face.tobytes())


class Frame:
    """Local (u, v, w) -> world: origin + u U + v V + w W (U, V, W orthonormal)."""

    def __init__(self, origin, U, V, W):
        self.o = np.asarray(origin, np.float64)
        self.U, self.V, self.W = (np.asarray(x, np.float64) for x in (U, V, W))

    def p(self, u, v, w):
        return self.o + u * self.U + v * self.V + w * self.W

    def n(self, nu, nv, nw):
        return nu * self.U + nv * self.V + nw * self.W


def opening(ul, ur, vb, vs, arch=True):
    """A wall opening: u in [ul, ur], from v = vb up to vs, then (if arch) a
    semicircle of radius (ur - ul) / 2 springing at vs."""
    return dict(ul=ul, ur=ur, vb=vb, vs=vs, arch=arch)


def wall(mesh: Mesh, fr: Frame, u0, u1, v0, v1, t, openings=(), seg=16,
         ends=True, top=True, bottom=True, front=True, back=True):
    """A slab u in [u0, u1], v in [v0, v1], w in [0, t] with openings through it.

    The front face (w = 0) faces -W, the back face (w = t) faces +W. Openings get
    jambs, sills, lintels and (for round arches) a smooth soffit.
    """
    ops = sorted(openings, key=lambda o: o["ul"])
    tris = []  # 2-D triangles in (u, v)

    def rect(ua, ub, va, vb_):
        if ub - ua > EPS and vb_ - va > EPS:
            tris.append(((ua, va), (ub, va), (ub, vb_)))
            tris.append(((ua, va), (ub, vb_), (ua, vb_)))

    def arch_angles(r, h):
        angs = {round(math.pi - k * math.pi / seg, 12) for k in range(seg + 1)}
        angs.add(round(math.atan2(h, -r), 12))
        angs.add(round(math.atan2(h, r), 12))
        return sorted(angs, reverse=True)

    def outer(xc, vs, r, h, a):
        c, s = math.cos(a), math.sin(a)
        ts = r / abs(c) if abs(c) > 1e-12 else math.inf
        tt = h / s if s > 1e-12 else math.inf
        tm = min(ts, tt)
        return (xc + tm * c, vs + tm * s)

    cur = u0
    for o in ops:
        rect(cur, o["ul"], v0, v1)
        rect(o["ul"], o["ur"], v0, o["vb"])
        if o["arch"]:
            r = (o["ur"] - o["ul"]) / 2
            xc = (o["ul"] + o["ur"]) / 2
            h = v1 - o["vs"]
            assert h >= r - 1e-9, "arch does not fit under the wall top"
            angs = arch_angles(r, h)
            for a0, a1 in zip(angs[:-1], angs[1:]):
                p0 = (xc + r * math.cos(a0), o["vs"] + r * math.sin(a0))
                p1 = (xc + r * math.cos(a1), o["vs"] + r * math.sin(a1))
                q0 = outer(xc, o["vs"], r, h, a0)
                q1 = outer(xc, o["vs"], r, h, a1)
                tris.append((p0, q0, q1))
                tris.append((p0, q1, p1))
        else:
            rect(o["ul"], o["ur"], o["vs"], v1)
        cur = o["ur"]
    rect(cur, u1, v0, v1)

    P = fr.p
    if front:
        nf = fr.n(0, 0, -1)
        for a, b, c in tris:
            mesh.tri(P(*a, 0), P(*b, 0), P(*c, 0), nf)
    if back:
        nb = fr.n(0, 0, 1)
        for a, b, c in tris:
            mesh.tri(P(*a, t), P(*b, t), P(*c, t), nb)

    for o in ops:
        ul, ur, vb, vs = o["ul"], o["ur"], o["vb"], o["vs"]
        if vs - vb > EPS:  # jambs
            mesh.quad(P(ul, vb, 0), P(ul, vs, 0), P(ul, vs, t), P(ul, vb, t), fr.n(1, 0, 0))
            mesh.quad(P(ur, vb, 0), P(ur, vs, 0), P(ur, vs, t), P(ur, vb, t), fr.n(-1, 0, 0))
        if vb - v0 > EPS:  # sill
            mesh.quad(P(ul, vb, 0), P(ur, vb, 0), P(ur, vb, t), P(ul, vb, t), fr.n(0, 1, 0))
        if o["arch"]:
            r = (ur - ul) / 2
            xc = (ul + ur) / 2
            angs = arch_angles(r, v1 - vs)
            for a0, a1 in zip(angs[:-1], angs[1:]):
                c0, s0, c1, s1 = math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1)
                p0 = (xc + r * c0, vs + r * s0)
                p1 = (xc + r * c1, vs + r * s1)
                n0, n1 = fr.n(-c0, -s0, 0), fr.n(-c1, -s1, 0)
                mesh.quad(P(*p0, 0), P(*p1, 0), P(*p1, t), P(*p0, t), n0, n1, n1, n0)
        else:  # lintel
            mesh.quad(P(ul, vs, 0), P(ur, vs, 0), P(ur, vs, t), P(ul, vs, t), fr.n(0, -1, 0))

    if top:
        mesh.quad(P(u0, v1, 0), P(u1, v1, 0), P(u1, v1, t), P(u0, v1, t), fr.n(0, 1, 0))
    if bottom:
        cur = u0
        segs = []
        for o in ops:
            if o["vb"] - v0 <= EPS:
                segs.append((cur, o["ul"]))
                cur = o["ur"]
        segs.append((cur, u1))
        for ua, ub in segs:
            if ub - ua > EPS:
                mesh.quad(P(ua, v0, 0), P(ub, v0, 0), P(ub, v0, t), P(ua, v0, t), fr.n(0, -1, 0))
    if ends:
        mesh.quad(P(u0, v0, 0), P(u0, v1, 0), P(u0, v1, t), P(u0, v0, t), fr.n(-1, 0, 0))
        mesh.quad(P(u1, v0, 0), P(u1, v1, 0), P(u1, v1, t), P(u1, v0, t), fr.n(1, 0, 0))


def column_rows(x, prefix, mesh_file, offset_x, positions_z):
    """Two mirrored rows of one column mesh, ids ``<prefix>-left-01`` ..."""
    for side, sx in (("left", offset_x), ("right", -offset_x)):
        for k, z in enumerate(positions_z):
            x.ply(f"{prefix}-{side}-{k + 1:02d}", mesh_file, "mat-stone", [("translate", (sx, 0, z))])


def column_mesh(base_w, base_h, r, shaft_top, cap_r, cap_top, abacus_w, top, segments=32):
    """A column standing at the origin: square plinth, smooth round shaft with a
    flared capital, square abacus on top."""
    m = Mesh()
    hb = base_w / 2
    m.box((-hb, 0, -hb), (hb, base_h, hb), skip=("-y",))
    m.lathe([[(r * 1.12, base_h), (r * 1.12, base_h + 0.06), (r, base_h + 0.14)],
             [(r, base_h + 0.14), (r, shaft_top)],
             [(r, shaft_top), (r + 0.35 * (cap_r - r), shaft_top + 0.5 * (cap_top - shaft_top)),
              (cap_r, cap_top)]], segments=segments)
    ha = abacus_w / 2
    m.box((-ha, cap_top, -ha), (ha, top, ha))
    return m


def barrel_vault(mesh: Mesh, xc, yc, radius, z0, z1, segments=48):
    """Inside of a half cylinder along Z (normals point down/inwards)."""
    angs = [math.pi * k / segments for k in range(segments + 1)]
    for a0, a1 in zip(angs[:-1], angs[1:]):
        c0, s0, c1, s1 = math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1)
        p0 = (xc + radius * c0, yc + radius * s0)
        p1 = (xc + radius * c1, yc + radius * s1)
        n0, n1 = (-c0, -s0, 0), (-c1, -s1, 0)
        mesh.quad((p0[0], p0[1], z0), (p1[0], p1[1], z0), (p1[0], p1[1], z1),
                  (p0[0], p0[1], z1), n0, n1, n1, n0)


# --------------------------------------------------------------------------
# Textures (seeded, tileable)
# --------------------------------------------------------------------------

def periodic_noise(rng, size, cells):
    g = rng.random((cells, cells))
    x = np.arange(size) / size * cells
    i0 = np.floor(x).astype(int)
    f = x - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    i0 = i0 % cells
    a = g[np.ix_(i0, i0)]
    b = g[np.ix_(i0, i1)]
    c = g[np.ix_(i1, i0)]
    d = g[np.ix_(i1, i1)]
    fy, fx = f[:, None], f[None, :]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def fbm(rng, size, base=4, octaves=5):
    out = np.zeros((size, size))
    amp, tot = 1.0, 0.0
    for k in range(octaves):
        out += amp * periodic_noise(rng, size, base * 2 ** k)
        tot += amp
        amp *= 0.5
    return out / tot


def write_png(path: Path, rgb01: np.ndarray):
    import mitsuba as mi
    arr = np.ascontiguousarray(np.clip(np.round(rgb01 * 255.0), 0, 255).astype(np.uint8))
    bmp = mi.Bitmap(arr)
    bmp.set_srgb_gamma(True)
    bmp.write(str(path))


def make_marble(path: Path, size=256):
    """2 x 2 marble tiles (cream and grey-green) with veins and thin grout."""
    rng = np.random.default_rng(1234)
    t1 = fbm(rng, size, 4, 5)
    t2 = fbm(rng, size, 8, 4)
    y, x = np.mgrid[0:size, 0:size] / size
    veins = np.abs(np.sin(2 * math.pi * (2 * x + 3 * y) + 9.0 * t1))
    veins2 = np.abs(np.sin(2 * math.pi * (3 * x - 2 * y) + 7.0 * t2))
    v = np.minimum(veins ** 0.35, 0.6 + 0.4 * veins2 ** 0.5)
    tile = ((x < 0.5) ^ (y < 0.5))
    base_a = np.array([0.93, 0.90, 0.84])
    base_b = np.array([0.62, 0.66, 0.62])
    vein_a = np.array([0.55, 0.52, 0.50])
    vein_b = np.array([0.30, 0.34, 0.32])
    base = np.where(tile[..., None], base_a, base_b)
    vein = np.where(tile[..., None], vein_a, vein_b)
    col = vein + (base - vein) * v[..., None]
    col *= (0.92 + 0.08 * t2)[..., None]
    g = (np.minimum(x % 0.5, 0.5 - x % 0.5) < 1.0 / size) | (np.minimum(y % 0.5, 0.5 - y % 0.5) < 1.0 / size)
    col[g] = [0.35, 0.33, 0.30]
    write_png(path, col)


def make_planks(path: Path, size=256):
    """4 oak boards across (u), staggered end joints along (v), with grain."""
    rng = np.random.default_rng(4321)
    n1 = fbm(rng, size, 4, 5)
    n2 = fbm(rng, size, 16, 3)
    y, x = np.mgrid[0:size, 0:size] / size
    boards = 4
    b = np.floor(x * boards).astype(int)
    tone = np.array([0.95, 1.10, 0.85, 1.02])[b]
    offset = np.array([0.0, 0.5, 0.25, 0.75])[b]
    yy = (y + offset) % 1.0
    grain = 0.5 + 0.5 * np.sin(2 * math.pi * (x * boards * 6 + 3.0 * n1 + 0.3 * yy))
    base = np.array([0.50, 0.31, 0.16])
    dark = np.array([0.33, 0.19, 0.09])
    col = dark + (base - dark) * (0.55 + 0.45 * grain)[..., None]
    col *= (tone * (0.9 + 0.2 * n2))[..., None]
    seam_u = np.minimum((x * boards) % 1.0, 1.0 - (x * boards) % 1.0) < boards * 1.0 / size
    seam_v = np.minimum(yy % 0.5, 0.5 - yy % 0.5) < 1.0 / size
    col[seam_u | seam_v] = [0.16, 0.09, 0.05]
    write_png(path, np.clip(col, 0, 1))


def make_sky(path: Path, w=128, h=64):
    """Lat-long sky (row 0 = +Y zenith): blue zenith, pale horizon, dim ground."""
    import mitsuba as mi
    theta = (np.arange(h) + 0.5) / h * math.pi
    elev = math.pi / 2 - theta
    zen = np.array([0.18, 0.36, 0.85])
    hor = np.array([0.80, 0.88, 1.00])
    gnd = np.array([0.22, 0.21, 0.19])
    rows = np.zeros((h, 3))
    for i, e in enumerate(elev):
        if e >= 0:
            t = math.sin(e) ** 0.6
            rows[i] = hor + (zen - hor) * t
        else:
            t = min(1.0, -math.sin(e) * 6.0)
            rows[i] = hor * 0.6 + (gnd - hor * 0.6) * t
    img = np.repeat(rows[:, None, :], w, axis=1).astype(np.float32)
    mi.Bitmap(np.ascontiguousarray(img)).write(str(path))


# --------------------------------------------------------------------------
# XML writing
# --------------------------------------------------------------------------

def f(v):
    s = f"{float(v):.6g}"
    return "0" if s == "-0" else s


def vec(v):
    return ", ".join(f(x) for x in v)


class XML:
    def __init__(self, title):
        self.lines = ['<?xml version="1.0" encoding="utf-8"?>',
                      f"<!-- {title} -->",
                      "<!-- Generated by tools/make_scenes.py; edit the generator, not this file. -->",
                      '<scene version="3.0.0">']
        self.ids = set()

    def _id(self, i):
        assert i not in self.ids, f"duplicate id {i}"
        self.ids.add(i)
        return i

    def add(self, s):
        self.lines.append(s)

    def comment(self, s):
        self.lines.append(f"\n    <!-- {s} -->")

    @staticmethod
    def transform(ops, name="to_world", indent="        "):
        out = [f'{indent}<transform name="{name}">']
        for op in ops:
            kind = op[0]
            if kind == "scale":
                out.append(f'{indent}    <scale x="{f(op[1][0])}" y="{f(op[1][1])}" z="{f(op[1][2])}"/>')
            elif kind == "rotate":
                ax = op[1]
                out.append(f'{indent}    <rotate x="{f(ax[0])}" y="{f(ax[1])}" z="{f(ax[2])}" angle="{f(op[2])}"/>')
            elif kind == "translate":
                out.append(f'{indent}    <translate x="{f(op[1][0])}" y="{f(op[1][1])}" z="{f(op[1][2])}"/>')
            elif kind == "lookat":
                out.append(f'{indent}    <lookat origin="{vec(op[1])}" target="{vec(op[2])}" up="{vec(op[3])}"/>')
        out.append(f"{indent}</transform>")
        return "\n".join(out)

    # ---- cameras
    def sensor(self, name, origin, target, fov, near=0.05, far=200.0, up=(0, 1, 0)):
        self._id(name)
        self.add(f"""
    <sensor type="perspective" id="{name}">
        <string name="fov_axis" value="y"/>
        <float name="fov" value="{f(fov)}"/>
        <float name="near_clip" value="{f(near)}"/>
        <float name="far_clip" value="{f(far)}"/>
{self.transform([("lookat", origin, target, up)])}
        <sampler type="independent">
            <integer name="sample_count" value="1"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="1280"/>
            <integer name="height" value="720"/>
            <rfilter type="box"/>
        </film>
    </sensor>""")

    # ---- materials
    def diffuse(self, i, color, twosided=False):
        self._id(i)
        inner = f'<bsdf type="diffuse">\n            <rgb name="reflectance" value="{vec(color)}"/>\n        </bsdf>'
        if twosided:
            self.add(f'    <bsdf type="twosided" id="{i}">\n        {inner}\n    </bsdf>')
        else:
            inner = inner.replace('<bsdf type="diffuse">', f'<bsdf type="diffuse" id="{i}">', 1)
            self.add("    " + inner.replace("\n        ", "\n    "))

    def mirror(self, i):
        self._id(i)
        self.add(f'    <bsdf type="conductor" id="{i}">\n        <string name="material" value="none"/>\n    </bsdf>')

    def rough_conductor(self, i, alpha, material="Al"):
        """GGX rough metal (Mitsuba samples its visible normals): a glossy reflector of roughness alpha."""
        self._id(i)
        self.add(f'    <bsdf type="roughconductor" id="{i}">\n        <string name="material" value="{material}"/>\n'
                 f'        <string name="distribution" value="ggx"/>\n'
                 f'        <float name="alpha" value="{f(alpha)}"/>\n    </bsdf>')

    def plastic_bitmap(self, i, filename, uv_scale):
        self._id(i)
        self.add(f"""    <bsdf type="plastic" id="{i}">
        <float name="int_ior" value="1.5"/>
        <float name="ext_ior" value="1.0"/>
        <texture type="bitmap" name="diffuse_reflectance">
            <string name="filename" value="{filename}"/>
            <string name="filter_type" value="bilinear"/>
            <string name="wrap_mode" value="repeat"/>
{self.transform([("scale", (uv_scale[0], uv_scale[1], 1))], name="to_uv", indent="            ")}
        </texture>
    </bsdf>""")

    def plastic_checker(self, i, c0, c1, uv_scale):
        self._id(i)
        self.add(f"""    <bsdf type="plastic" id="{i}">
        <float name="int_ior" value="1.5"/>
        <float name="ext_ior" value="1.0"/>
        <texture type="checkerboard" name="diffuse_reflectance">
            <rgb name="color0" value="{vec(c0)}"/>
            <rgb name="color1" value="{vec(c1)}"/>
{self.transform([("scale", (uv_scale[0], uv_scale[1], 1))], name="to_uv", indent="            ")}
        </texture>
    </bsdf>""")

    # ---- shapes
    def _shape(self, kind, i, bsdf, body="", ops=None):
        self._id(i)
        tw = ("\n" + self.transform(ops)) if ops else ""
        body = ("\n" + body) if body else ""
        self.add(f'    <shape type="{kind}" id="{i}">{body}{tw}\n        <ref id="{bsdf}"/>\n    </shape>')

    def ply(self, i, filename, bsdf, ops=None):
        self._shape("ply", i, bsdf, f'        <string name="filename" value="{filename}"/>', ops)

    def sphere(self, i, center, radius, bsdf):
        self._shape("sphere", i, bsdf,
                    f'        <point name="center" value="{vec(center)}"/>\n'
                    f'        <float name="radius" value="{f(radius)}"/>')

    def cube(self, i, bsdf, center, size, rot_y=0.0):
        ops = [("scale", tuple(s / 2 for s in size))]
        if rot_y:
            ops.append(("rotate", (0, 1, 0), rot_y))
        ops.append(("translate", center))
        self._shape("cube", i, bsdf, "", ops)

    def rect_y(self, i, bsdf, cx, cz, sx, sz, y, down=False):
        """Horizontal rectangle; normal +Y (or -Y with down=True). u ~ +x, v ~ -z."""
        ops = [("scale", (sx / 2, sz / 2, 1)), ("rotate", (1, 0, 0), 90 if down else -90),
               ("translate", (cx, y, cz))]
        self._shape("rectangle", i, bsdf, "", ops)

    def rect_ops(self, i, bsdf, ops):
        self._shape("rectangle", i, bsdf, "", ops)

    # ---- emitters
    def point(self, i, pos, intensity):
        self._id(i)
        self.add(f'    <emitter type="point" id="{i}">\n        <point name="position" value="{vec(pos)}"/>\n'
                 f'        <rgb name="intensity" value="{vec(intensity)}"/>\n    </emitter>')

    def sun(self, i, direction, irradiance):
        self._id(i)
        d = _unit(direction)
        self.add(f'    <emitter type="directional" id="{i}">\n        <vector name="direction" value="{vec(d)}"/>\n'
                 f'        <rgb name="irradiance" value="{vec(irradiance)}"/>\n    </emitter>')

    def spot(self, i, origin, target, intensity, cutoff, beam):
        self._id(i)
        self.add(f"""    <emitter type="spot" id="{i}">
{self.transform([("lookat", origin, target, (0, 1, 0))])}
        <rgb name="intensity" value="{vec(intensity)}"/>
        <float name="cutoff_angle" value="{f(cutoff)}"/>
        <float name="beam_width" value="{f(beam)}"/>
    </emitter>""")

    def sky(self, i="sky", filename="meshes/sky.exr", scale=1.0):
        self._id(i)
        self.add(f'    <emitter type="envmap" id="{i}">\n        <string name="filename" value="{filename}"/>\n'
                 f'        <float name="scale" value="{f(scale)}"/>\n    </emitter>')

    def write(self, path: Path):
        path.write_text("\n".join(self.lines) + "\n</scene>\n", encoding="utf-8")


STATS: dict = {}
WRITTEN: set = set()


def save_mesh(name: str, mesh: Mesh) -> str:
    mesh.write_ply(MESHES / f"{name}.ply")
    STATS[name] = mesh.triangles
    WRITTEN.add(f"{name}.ply")
    return f"meshes/{name}.ply"


# --------------------------------------------------------------------------
# 1. mirror-sphere
# --------------------------------------------------------------------------

def scene_mirror_sphere():
    x = XML("mirror-sphere: diffuse spheres above a perfect-mirror plane at y = 0")
    x.comment("views")
    x.sensor("front", (0, 1.7, 0), (0, -0.98, 10), 45)
    x.sensor("low", (0.4, 0.35, 0.5), (0.1, 0.45, 10), 40)
    x.comment("materials")
    x.mirror("mat-mirror")
    spheres = [
        ("sphere-red", (-0.3, 1.0, 5.0), 0.8, (0.75, 0.12, 0.10)),
        ("sphere-blue", (-0.7, 1.75, 11.5), 1.2, (0.12, 0.25, 0.75)),
        ("sphere-yellow", (-2.3, 3.05, 7.5), 0.8, (0.85, 0.70, 0.12)),
        ("sphere-green", (1.6, 0.62, 3.5), 0.55, (0.15, 0.65, 0.18)),
        ("sphere-purple", (-4.7, 0.8, 6.5), 0.6, (0.50, 0.18, 0.62)),
    ]
    for name, _, _, col in spheres:
        x.diffuse("mat-" + name.split("-")[1], col)
    x.comment("geometry: 24 m x 24 m mirror, analytic spheres (none touch the plane or each other)")
    x.rect_y("mirror-plane", "mat-mirror", 0, 6, 24, 24, 0.0)
    for name, c, r, _ in spheres:
        x.sphere(name, c, r, "mat-" + name.split("-")[1])
    x.comment("lights: points light the scene; the sky only shows in escaped rays")
    x.point("key-light", (3.0, 8.0, 2.0), (220, 212, 200))
    x.point("fill-light", (-3.0, 3.5, -1.0), (45, 47, 52))
    x.point("low-light", (-0.5, 0.25, 2.0), (14, 14, 14))
    x.sky()
    x.write(SCENES / "mirror-sphere.xml")
    return dict(triangles=2)


# --------------------------------------------------------------------------
# 2. cornell-mirror
# --------------------------------------------------------------------------

def scene_cornell_mirror():
    L = 5.5
    h = L / 2
    t = 0.1
    x = XML("cornell-mirror: a Cornell box (5.5 m) whose floor is a perfect mirror")
    x.comment("views")
    x.sensor("front", (0, 3.6, -3.2), (0, 0.0, 5.5), 50)
    x.sensor("corner", (-2.4, 4.0, 0.3), (1.2, 0.0, 4.6), 60)
    x.comment("materials")
    x.mirror("mat-mirror")
    x.diffuse("mat-white", (0.73, 0.73, 0.70))
    x.diffuse("mat-red", (0.63, 0.07, 0.05))
    x.diffuse("mat-green", (0.12, 0.46, 0.10))
    x.diffuse("mat-sphere", (0.80, 0.72, 0.35))
    x.comment("box: open towards -z (the camera); +x is the image's left side")
    x.rect_y("floor", "mat-mirror", 0, h, L, L, 0.0)
    x.cube("wall-left", "mat-red", (h + t / 2, h, (L + t) / 2), (t, L, L + t))
    x.cube("wall-right", "mat-green", (-h - t / 2, h, (L + t) / 2), (t, L, L + t))
    x.cube("ceiling", "mat-white", (0, L + t / 2, (L + t) / 2), (L + 2 * t, t, L + t))
    # back wall with a window to the sky (what escaped reflections in the floor see)
    m = Mesh()
    fr = Frame((-h - t, 0, L), (1, 0, 0), (0, 1, 0), (0, 0, 1))
    wall(m, fr, 0, L + 2 * t, 0, L, t, [opening(h + t - 1.3, h + t + 0.5, 1.3, 3.3, arch=False)])
    x.ply("wall-back", save_mesh("cornell-wall-back", m), "mat-white")
    x.comment("classic tall and short blocks (rotated), plus a sphere hanging in the air")
    x.cube("short-box", "mat-white", (-1.35, 0.7, 1.8), (1.4, 1.4, 1.4), rot_y=-17)
    x.cube("tall-box", "mat-white", (1.3, 1.4, 4.1), (1.4, 2.8, 1.4), rot_y=17)
    x.sphere("sphere", (0.9, 1.45, 1.9), 0.55, "mat-sphere")
    x.comment("light: one point light under the ceiling; the sky only shows in escaped rays")
    x.point("ceiling-light", (0.0, 4.9, 0.9), (95, 87, 75))
    x.sky()
    x.write(SCENES / "cornell-mirror.xml")
    


# --------------------------------------------------------------------------
# 3. atrium
# --------------------------------------------------------------------------

def scene_atrium():
    x = XML("atrium: a colonnaded hall open to the sky, banners, polished marble floor")
    LEN = 30.0
    NX = 4.0          # column rows at x = +-4
    AX = 7.5          # outer aisle walls
    cz = [1.5 + 3.0 * k for k in range(10)]
    x.comment("views")
    x.sensor("nave", (0.0, 1.7, 1.0), (0.0, -3.4, 30.0), 60)
    x.sensor("aisle", (5.6, 1.7, 2.0), (-2.0, -1.1, 16.0), 60)
    x.comment("materials")
    x.plastic_bitmap("mat-marble", "meshes/marble.png", (15 / 2, 30 / 2))
    x.diffuse("mat-stone", (0.72, 0.66, 0.55))
    x.diffuse("mat-plaster", (0.80, 0.74, 0.62))
    x.diffuse("mat-roof", (0.55, 0.50, 0.45))
    x.diffuse("mat-terracotta", (0.62, 0.30, 0.16))
    x.diffuse("mat-ground", (0.35, 0.38, 0.25))
    banners = {"red": (0.70, 0.08, 0.07), "blue": (0.08, 0.18, 0.65),
               "yellow": (0.85, 0.68, 0.10), "green": (0.08, 0.50, 0.16)}
    for k, c in banners.items():
        x.diffuse(f"mat-banner-{k}", c, twosided=True)

    x.comment("floor (whole hall incl. aisles) and the ground outside the far door")
    x.rect_y("floor", "mat-marble", 0, LEN / 2, 2 * AX, LEN, 0.0)
    x.rect_y("ground", "mat-ground", 0, LEN + 25.0, 80.0, 49.4, -0.02)

    x.comment("columns: 2 rows of 10")
    column_rows(x, "column", save_mesh("atrium-column", column_mesh(0.9, 0.35, 0.28, 3.55, 0.42, 3.85, 0.82, 4.0)),
                NX, cz)

    x.comment("arcades (round arches on the columns) and upper galleries with arched openings")
    for side, sgn in (("left", 1), ("right", -1)):
        # ground arcade: wall above the capitals, v in [4, 6]
        m = Mesh()
        wt = 0.6
        fr = Frame((sgn * (NX - wt / 2), 0, 0), (0, 0, 1), (0, 1, 0), (sgn, 0, 0))
        ops = [opening(cz[k] + 0.41, cz[k + 1] - 0.41, 4.0, 4.0) for k in range(9)]
        wall(m, fr, 0, LEN, 4.0, 6.3, wt, ops, bottom=True)
        x.ply(f"arcade-{side}", save_mesh(f"atrium-arcade-{side}", m), "mat-stone")
        # upper gallery wall, v in [6.3, 10]
        m = Mesh()
        wt = 0.5
        fr = Frame((sgn * (NX - wt / 2), 0, 0), (0, 0, 1), (0, 1, 0), (sgn, 0, 0))
        ops = [opening(cz[k] + 0.5, cz[k + 1] - 0.5, 7.1, 8.2) for k in range(9)]
        wall(m, fr, 0, LEN, 6.3, 10.0, wt, ops, bottom=False)
        x.ply(f"gallery-{side}", save_mesh(f"atrium-gallery-{side}", m), "mat-plaster")
        # aisle ceiling / gallery floor slab and gallery roof
        x.cube(f"aisle-ceiling-{side}", "mat-plaster",
               (sgn * (NX + 0.3 + (AX - NX - 0.3) / 2), 6.15, LEN / 2), (AX - NX - 0.3, 0.3, LEN))
        x.cube(f"gallery-roof-{side}", "mat-roof",
               (sgn * (NX + 0.25 + (AX - NX - 0.25) / 2), 10.15, LEN / 2), (AX - NX - 0.25, 0.3, LEN))
        x.cube(f"outer-wall-{side}", "mat-plaster",
               (sgn * (AX + 0.15), 5.15, LEN / 2), (0.3, 10.3, LEN + 0.6))

    x.comment("end walls; the far one has an arched door to the outside")
    m = Mesh()
    fr = Frame((-AX - 0.3, 0, LEN), (1, 0, 0), (0, 1, 0), (0, 0, 1))
    wall(m, fr, 0, 2 * AX + 0.6, 0, 10.3, 0.3, [opening(AX + 0.3 - 1.5, AX + 0.3 + 1.5, 0.0, 3.4)])
    x.ply("end-wall-far", save_mesh("atrium-end-wall-far", m), "mat-plaster")
    x.cube("end-wall-near", "mat-plaster", (0, 5.15, -0.15), (2 * AX + 0.6, 10.3, 0.3))

    x.comment("banners hanging in front of the galleries (twosided thin sheets)")
    names = list(banners)
    for side, sgn in (("left", 1), ("right", -1)):
        for k, z in enumerate((6.0, 12.0, 18.0, 24.0)):
            c = names[(k + (1 if sgn < 0 else 0)) % 4]
            ops = [("scale", (0.8, 1.5, 1)), ("rotate", (0, 1, 0), -90 * sgn),
                   ("translate", (sgn * (NX - 0.25 - 0.3), 8.15, z))]
            x.rect_ops(f"banner-{side}-{k + 1}-{c}", f"mat-banner-{c}", ops)

    x.comment("stone planters along the colonnades and a fountain basin: wide bowls on narrow feet,"
              " their flat undersides face the floor")
    planter = Mesh()
    planter.lathe([[(0.32, 0.0), (0.32, 0.06)], [(0.32, 0.06), (0.16, 0.06)], [(0.16, 0.06), (0.14, 0.38)],
                   [(0.14, 0.38), (0.40, 0.44), (0.62, 0.50)], [(0.62, 0.50), (0.66, 0.80)],
                   [(0.66, 0.80), (0.58, 0.80)], [(0.58, 0.80), (0.57, 0.72)], [(0.57, 0.72), (0.0, 0.72)]],
                  segments=32)
    pfile = save_mesh("atrium-planter", planter)
    for side, sgn in (("left", 1), ("right", -1)):
        for k, z in enumerate((3.0, 9.0, 15.0, 21.0)):
            x.ply(f"planter-{side}-{k + 1}", pfile, "mat-terracotta", [("translate", (sgn * 3.1, 0, z))])
    fountain = Mesh()
    fountain.lathe([[(0.55, 0.0), (0.55, 0.08)], [(0.55, 0.08), (0.32, 0.08)], [(0.32, 0.08), (0.30, 0.45)],
                    [(0.30, 0.45), (0.9, 0.50), (1.45, 0.56)], [(1.45, 0.56), (1.50, 0.92)],
                    [(1.50, 0.92), (1.36, 0.92)], [(1.36, 0.92), (1.34, 0.76)], [(1.34, 0.76), (0.14, 0.76)],
                    [(0.14, 0.76), (0.14, 1.45), (0.30, 1.52)], [(0.30, 1.52), (0.30, 1.60)],
                    [(0.30, 1.60), (0.0, 1.60)]], segments=48)
    x.ply("fountain", save_mesh("atrium-fountain", fountain), "mat-stone", [("translate", (0.0, 0, 9.0))])

    # Five lights: every light costs a shadow ray per shaded point, and this
    # scene is the ground-truth benchmark's (`ssrtruth bench gt`).
    x.comment("lights: sun into the open nave, two lamps in the nave, one in each aisle")
    x.sun("sun", (0.32, -0.85, 0.42), (3.2, 3.0, 2.7))
    x.point("nave-lamp-1", (0.0, 3.6, 7.0), (45, 42, 36))
    x.point("nave-lamp-2", (0.0, 3.6, 19.0), (45, 42, 36))
    for side, sgn in (("left", 1), ("right", -1)):
        x.point(f"aisle-lamp-{side}", (sgn * 5.9, 5.5, 13.0), (70, 62, 50))
    x.sky()
    x.write(SCENES / "atrium.xml")


# --------------------------------------------------------------------------
# 4. table-room
# --------------------------------------------------------------------------

def chair(x: XML, name, cx, cz, facing_deg, bsdf):
    """Seat 0.45 m high; facing_deg: direction the sitter looks, 0 = +z."""
    a = math.radians(facing_deg)
    fwd = np.array([math.sin(a), 0, math.cos(a)])
    right = np.array([math.cos(a), 0, -math.sin(a)])
    c = np.array([cx, 0, cz])
    x.cube(f"{name}-seat", bsdf, tuple(c + [0, 0.45, 0]), (0.44, 0.04, 0.44), rot_y=facing_deg)
    back = c - fwd * 0.2
    x.cube(f"{name}-back", bsdf, tuple(back + [0, 0.73, 0]), (0.44, 0.5, 0.04), rot_y=facing_deg)
    k = 1
    for sf in (-1, 1):
        for sr in (-1, 1):
            p = c + fwd * sf * 0.19 + right * sr * 0.19
            x.cube(f"{name}-leg-{k}", bsdf, tuple(p + [0, 0.215, 0]), (0.04, 0.43, 0.04), rot_y=facing_deg)
            k += 1


def scene_table_room():
    x = XML("table-room: a room with a polished wooden floor, a table, chairs and open windows")
    W2, D, H, T = 3.0, 5.0, 3.0, 0.15
    x.comment("views")
    x.sensor("table", (-1.7, 1.6, 0.35), (0.25, 0.55, 3.3), 55)
    x.sensor("window", (1.2, 1.25, 0.45), (-0.5, 1.1, 5.0), 55)
    x.comment("materials")
    x.plastic_bitmap("mat-planks", "meshes/planks.png", (6.0 / 0.6, 5.0 / 1.0))
    x.diffuse("mat-wall", (0.78, 0.75, 0.68))
    x.diffuse("mat-ceiling", (0.82, 0.82, 0.80))
    x.diffuse("mat-table", (0.42, 0.26, 0.14))
    x.diffuse("mat-chair", (0.20, 0.38, 0.55))
    x.diffuse("mat-ground", (0.30, 0.40, 0.20))
    x.diffuse("mat-cord", (0.1, 0.1, 0.1))
    x.comment("room shell: floor, ceiling, walls with real openings")
    x.rect_y("floor", "mat-planks", 0, D / 2, 2 * W2, D, 0.0)
    x.rect_y("ground", "mat-ground", 0, D / 2, 80.0, 80.0, -0.02)
    x.cube("ceiling", "mat-ceiling", (0, H + 0.05, D / 2), (2 * W2 + 2 * T, 0.1, D + 2 * T))
    m = Mesh()  # back wall z = 5, two windows
    fr = Frame((-W2 - T, 0, D), (1, 0, 0), (0, 1, 0), (0, 0, 1))
    wall(m, fr, 0, 2 * W2 + 2 * T, 0, H, T,
         [opening(W2 + T - 2.2, W2 + T - 0.8, 0.85, 2.35, arch=False),
          opening(W2 + T + 0.8, W2 + T + 2.2, 0.85, 2.35, arch=False)])
    x.ply("wall-back", save_mesh("room-wall-back", m), "mat-wall")
    m = Mesh()  # left wall x = +3 (image left), one window
    fr = Frame((W2, 0, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0))
    wall(m, fr, 0, D, 0, H, T, [opening(1.4, 3.4, 0.85, 2.35, arch=False)])
    x.ply("wall-left", save_mesh("room-wall-left", m), "mat-wall")
    m = Mesh()  # right wall x = -3, an open door
    fr = Frame((-W2, 0, 0), (0, 0, 1), (0, 1, 0), (-1, 0, 0))
    wall(m, fr, 0, D, 0, H, T, [opening(3.6, 4.5, 0.0, 2.1, arch=False)])
    x.ply("wall-right", save_mesh("room-wall-right", m), "mat-wall")
    x.cube("wall-front", "mat-wall", (0, H / 2, -T / 2), (2 * W2 + 2 * T, H, T))

    x.comment("table (top + 4 legs) and 4 chairs")
    tx, tz = 0.0, 2.9
    x.cube("table-top", "mat-table", (tx, 0.735, tz), (1.6, 0.05, 0.9))
    k = 1
    for sx in (-1, 1):
        for sz in (-1, 1):
            x.cube(f"table-leg-{k}", "mat-table", (tx + sx * 0.72, 0.355, tz + sz * 0.37), (0.06, 0.71, 0.06))
            k += 1
    chair(x, "chair-1", tx - 1.05, tz - 0.05, 90, "mat-chair")
    chair(x, "chair-2", tx + 1.05, tz + 0.1, -90, "mat-chair")
    chair(x, "chair-3", tx - 0.4, tz + 0.75, 180, "mat-chair")
    chair(x, "chair-4", tx + 0.45, tz + 0.72, 185, "mat-chair")
    x.cube("lamp-cord", "mat-cord", (tx, 2.83, tz), (0.015, 0.34, 0.015))

    x.comment("lights: ceiling lamp, sun through the windows, a soft fill by the door")
    x.point("ceiling-lamp", (tx, 2.55, tz), (16, 15, 13))
    x.sun("sun", (0.35, -0.55, -0.78), (4.0, 3.7, 3.2))
    x.point("fill-light", (0.5, 2.3, 0.6), (4.0, 4.0, 4.2))
    x.sky()
    x.write(SCENES / "table-room.xml")


# --------------------------------------------------------------------------
# 5. nave
# --------------------------------------------------------------------------

def pew_mesh(length=2.8):
    m = Mesh()
    """A pew facing +z (towards the altar): seat, backrest at the -z side, end panels."""
    m.box((0.05, 0.42, 0.0), (length - 0.05, 0.47, 0.45))    # seat
    m.box((0.05, 0.47, -0.02), (length - 0.05, 1.0, 0.03))   # backrest
    m.box((0.0, 0.0, -0.05), (0.05, 1.0, 0.5), skip=("-y",))  # end panels
    m.box((length - 0.05, 0.0, -0.05), (length, 1.0, 0.5), skip=("-y",))
    return m


def scene_nave():
    x = XML("nave: a cathedral nave with pillars, a barrel vault, steps up to an altar, marble floor")
    LEN, NX, AX = 32.0, 4.5, 8.0
    pz = [2.0 + 4.0 * k for k in range(8)]
    x.comment("views")
    x.sensor("aisle", (0.0, 1.7, 0.8), (0.0, -2.4, 30.0), 60)
    x.sensor("altar", (-2.5, 1.7, 11.0), (0.8, -0.8, 27.0), 55)
    x.comment("materials")
    x.plastic_checker("mat-marble", (0.80, 0.77, 0.70), (0.32, 0.30, 0.28), (16.0, 32.0))
    x.plastic_checker("mat-marble-platform", (0.80, 0.77, 0.70), (0.32, 0.30, 0.28), (8.0, 10.0))
    x.diffuse("mat-stone", (0.70, 0.67, 0.60))
    x.diffuse("mat-vault", (0.78, 0.76, 0.70))
    x.diffuse("mat-carpet", (0.60, 0.05, 0.06))
    x.diffuse("mat-wood", (0.35, 0.20, 0.10))
    x.diffuse("mat-altar", (0.85, 0.83, 0.78))
    x.comment("floor, raised platform, steps with a carpet")
    x.rect_y("floor", "mat-marble", 0, LEN / 2, 2 * AX, LEN, 0.0)
    z0, rise, tread, nsteps = 20.25, 0.2, 0.35, 5
    ztop = z0 + nsteps * tread
    top_y = nsteps * rise
    x.rect_y("altar-platform", "mat-marble-platform", 0, (ztop + LEN) / 2, 2 * (NX - 0.5), LEN - ztop, top_y)
    m = Mesh()
    hx = NX - 0.5
    m.quad((-hx, 0, ztop), (-hx, top_y, ztop), (-hx, top_y, LEN), (-hx, 0, LEN), (-1, 0, 0))
    m.quad((hx, 0, ztop), (hx, top_y, ztop), (hx, top_y, LEN), (hx, 0, LEN), (1, 0, 0))
    x.ply("platform-sides", save_mesh("nave-platform-sides", m), "mat-stone")
    m = Mesh()
    for k in range(nsteps):
        za, zb = z0 + k * tread, z0 + (k + 1) * tread
        ya, yb = k * rise, (k + 1) * rise
        m.quad((-hx, ya, za), (hx, ya, za), (hx, yb, za), (-hx, yb, za), (0, 0, -1))
        m.quad((-hx, yb, za), (hx, yb, za), (hx, yb, zb), (-hx, yb, zb), (0, 1, 0))
        for sx in (-1, 1):
            m.quad((sx * hx, 0, za), (sx * hx, yb, za), (sx * hx, yb, zb), (sx * hx, 0, zb), (sx, 0, 0))
    x.ply("steps", save_mesh("nave-steps", m), "mat-stone")
    m = Mesh()
    cw, e = 1.2, 0.012
    m.quad((-cw, e, 18.8), (cw, e, 18.8), (cw, e, z0 - e), (-cw, e, z0 - e), (0, 1, 0))
    for sx in (-1, 1):
        m.quad((sx * cw, 0, 18.8), (sx * cw, e, 18.8), (sx * cw, e, z0 - e), (sx * cw, 0, z0 - e), (sx, 0, 0))
    m.quad((-cw, 0, 18.8), (cw, 0, 18.8), (cw, e, 18.8), (-cw, e, 18.8), (0, 0, -1))
    for k in range(nsteps):
        za, zb = z0 + k * tread - e, z0 + (k + 1) * tread - e
        ya, yb = k * rise + e, (k + 1) * rise + e
        m.quad((-cw, ya, za), (cw, ya, za), (cw, yb, za), (-cw, yb, za), (0, 0, -1))
        zb2 = zb if k < nsteps - 1 else 25.0
        m.quad((-cw, yb, za), (cw, yb, za), (cw, yb, zb2), (-cw, yb, zb2), (0, 1, 0))
    x.ply("carpet", save_mesh("nave-carpet", m), "mat-carpet")
    x.cube("altar-table", "mat-altar", (0, top_y + 0.5, 28.0), (2.4, 1.0, 1.0))

    x.comment("pillars: 2 rows of 8")
    column_rows(x, "pillar", save_mesh("nave-pillar", column_mesh(1.0, 0.45, 0.4, 5.35, 0.58, 5.8, 1.1, 6.0)),
                NX, pz)

    x.comment("arcades, clerestory walls with arched windows, aisle walls and ceilings")
    for side, sgn in (("left", 1), ("right", -1)):
        m = Mesh()
        wt = 0.8
        fr = Frame((sgn * (NX - wt / 2), 0, 0), (0, 0, 1), (0, 1, 0), (sgn, 0, 0))
        ops = [opening(pz[k] + 0.56, pz[k + 1] - 0.56, 6.0, 6.0) for k in range(7)]
        wall(m, fr, 0, LEN, 6.0, 8.5, wt, ops)
        x.ply(f"arcade-{side}", save_mesh(f"nave-arcade-{side}", m), "mat-stone")
        m = Mesh()
        wt = 0.6
        fr = Frame((sgn * (NX - wt / 2), 0, 0), (0, 0, 1), (0, 1, 0), (sgn, 0, 0))
        ops = [opening(pz[k] + 1.4, pz[k + 1] - 1.4, 9.2, 10.6) for k in range(7)]
        wall(m, fr, 0, LEN, 8.5, 12.0, wt, ops, bottom=False)
        x.ply(f"clerestory-{side}", save_mesh(f"nave-clerestory-{side}", m), "mat-vault")
        m = Mesh()
        fr = Frame((sgn * AX, 0, 0), (0, 0, 1), (0, 1, 0), (sgn, 0, 0))
        ops = [opening(pz[k] + 1.3, pz[k + 1] - 1.3, 2.8, 5.2) for k in range(7)]
        wall(m, fr, 0, LEN, 0.0, 8.8, 0.3, ops, bottom=False)
        x.ply(f"aisle-wall-{side}", save_mesh(f"nave-aisle-wall-{side}", m), "mat-stone")
        x.cube(f"aisle-ceiling-{side}", "mat-vault",
               (sgn * (NX + 0.4 + (AX - NX - 0.4) / 2), 8.65, LEN / 2), (AX - NX - 0.4, 0.3, LEN))
    m = Mesh()
    barrel_vault(m, 0.0, 12.0, NX, 0.0, LEN)
    x.ply("vault", save_mesh("nave-vault", m), "mat-vault")
    m = Mesh()
    fr = Frame((-AX - 0.3, 0, LEN), (1, 0, 0), (0, 1, 0), (0, 0, 1))
    wall(m, fr, 0, 2 * AX + 0.6, 0, 16.6, 0.3, [opening(AX + 0.3 - 1.6, AX + 0.3 + 1.6, 4.6, 10.6)])
    x.ply("apse-wall", save_mesh("nave-apse-wall", m), "mat-stone")
    x.cube("entrance-wall", "mat-stone", (0, 8.3, -0.15), (2 * AX + 0.6, 16.6, 0.3))

    x.comment("pews: 4 rows each side of the central aisle")
    pewfile = save_mesh("nave-pew", pew_mesh(2.8))
    for side, x0 in (("left", 1.15), ("right", -3.95)):
        for k, z in enumerate((6.2, 7.5, 8.8, 10.1)):
            x.ply(f"pew-{side}-{k + 1}", pewfile, "mat-wood", [("translate", (x0, 0, z))])

    x.comment("lights: chandeliers along the nave, aisle lamps, an altar lamp, sun through the windows")
    for k, z in enumerate((3.5, 12.0, 20.0)):
        x.point(f"chandelier-{k + 1}", (0.0, 7.0, z), (110, 100, 85))
    for side, sgn in (("left", 1), ("right", -1)):
        x.point(f"aisle-lamp-{side}-1", (sgn * 6.4, 5.5, 8.0), (35, 32, 27))
        x.point(f"aisle-lamp-{side}-2", (sgn * 6.4, 5.5, 22.0), (35, 32, 27))
    x.point("altar-lamp", (0.0, 4.5, 26.0), (40, 36, 30))
    x.sun("sun", (-0.55, -0.65, 0.52), (3.5, 3.3, 3.0))
    x.sky()
    x.write(SCENES / "nave.xml")


# --------------------------------------------------------------------------
# 6. glossy-strips
# --------------------------------------------------------------------------

#: Roughness (GGX alpha) of the floor strips of glossy-strips, image left to right.
GLOSSY_STRIP_ALPHAS = (0.02, 0.05, 0.1, 0.2, 0.35, 0.5)


def scene_glossy_strips():
    x = XML("glossy-strips: one floor of rough-metal strips (alpha 0.02-0.5), objects, a room open on one side")
    W2, D, H = 4.0, 10.0, 3.5
    x.comment("views")
    x.sensor("strips", (0.0, 1.7, 0.4), (0.0, 0.25, 7.0), 55)
    x.sensor("low", (2.6, 0.55, 1.0), (-1.2, 0.35, 7.5), 50)
    x.comment("materials: one rough conductor per strip, diffuse everything else")
    for k, alpha in enumerate(GLOSSY_STRIP_ALPHAS):
        x.rough_conductor(f"mat-strip-{k + 1}", alpha)
    x.diffuse("mat-wall", (0.75, 0.73, 0.68))
    x.diffuse("mat-ceiling", (0.80, 0.80, 0.78))
    x.diffuse("mat-red", (0.70, 0.12, 0.10))
    x.diffuse("mat-green", (0.15, 0.55, 0.18))
    x.diffuse("mat-blue", (0.12, 0.25, 0.72))
    x.diffuse("mat-yellow", (0.85, 0.70, 0.15))
    x.comment("floor: six strips along the view, alpha rising from the image's left (+x) to its right (-x)")
    width = 2 * W2 / len(GLOSSY_STRIP_ALPHAS)
    for k in range(len(GLOSSY_STRIP_ALPHAS)):
        cx = W2 - width * (k + 0.5)
        x.rect_y(f"strip-{k + 1}", f"mat-strip-{k + 1}", cx, D / 2, width, D, 0.0)
    x.comment("room: back wall, left wall (+x) and ceiling; the right side (-x) and the front are open to the sky")
    x.cube("wall-back", "mat-wall", (0, H / 2, D + 0.075), (2 * W2 + 0.3, H, 0.15))
    x.cube("wall-left", "mat-wall", (W2 + 0.075, H / 2, D / 2), (0.15, H, D))
    x.cube("ceiling", "mat-ceiling", (0, H + 0.05, D / 2 + 1.0), (2 * W2 + 0.3, 0.1, D - 2.0))
    x.comment("objects standing on the strips, and a ball in the air (its underside is only in the floor)")
    x.cube("box-red", "mat-red", (2.2, 0.45, 6.0), (0.9, 0.9, 0.9), rot_y=20)
    x.cube("pillar-green", "mat-green", (-0.3, 1.1, 8.2), (0.6, 2.2, 0.6), rot_y=-10)
    x.sphere("ball-blue", (0.6, 0.5, 4.6), 0.5, "mat-blue")
    x.sphere("ball-yellow", (-2.3, 1.3, 5.6), 0.45, "mat-yellow")
    x.cube("box-open-side", "mat-red", (-3.3, 0.3, 3.2), (0.6, 0.6, 0.6), rot_y=35)
    x.comment("lights: two points under the ceiling, sun through the open side")
    x.point("key-light", (1.0, 2.3, 4.0), (30, 28, 25))
    x.point("fill-light", (-1.5, 2.2, 7.5), (12, 12, 13))
    x.sun("sun", (0.7, -0.55, 0.25), (2.5, 2.4, 2.2))
    x.sky()
    x.write(SCENES / "glossy-strips.xml")


# --------------------------------------------------------------------------
# catalogue
# --------------------------------------------------------------------------

CATALOG = {
    "default": "mirror-sphere",
    "scenes": {
        "mirror-sphere": {
            "file": "mirror-sphere.xml",
            "description": "Five diffuse analytic spheres floating above a 24 m x 24 m perfect-mirror plane "
                           "at y = 0 under a sky; simple enough to compute reflections analytically.",
            "default_view": "front",
            "environment_lighting": False,
            "shows": {
                "escaped": "most of the mirror: the sky reflected all around the sphere images",
                "offscreen": "the yellow sphere is cut by the top edge and the purple one by the right "
                             "edge; their reflections show the parts outside the frame",
                "backface": "the undersides of the near green sphere and of the red sphere: the crescent "
                            "on the horizon side of their reflections",
                "occluded": "the blue sphere stands behind the red one; the band of blue just above the "
                            "red sphere's reflection is hidden behind the red sphere in the image",
                "visible": "the camera-facing sides of the spheres, seen again in the mirror",
            },
        },
        "cornell-mirror": {
            "file": "cornell-mirror.xml",
            "description": "A 5.5 m Cornell box open towards the camera (red left wall, green right wall, "
                           "white back wall and ceiling, rotated short and tall blocks) with a "
                           "perfect-mirror floor, a window in the back wall and a hanging sphere.",
            "default_view": "front",
            "environment_lighting": False,
            "shows": {
                "escaped": "the back-wall window reflected in the floor between the blocks shows the sky",
                "offscreen": "along the bottom edge the floor reflects the upper back wall and the "
                             "ceiling, above the top of the frame",
                "backface": "the underside of the hanging sphere, seen in the floor below it",
                "occluded": "the part of the tall block hidden behind the sphere, seen in the floor "
                            "under the sphere",
                "visible": "walls and blocks that the camera also sees directly",
            },
        },
        "atrium": {
            "file": "atrium.xml",
            "description": "A 30 m colonnaded hall in the spirit of the Sponza atrium: two rows of columns "
                           "with round arches, upper galleries, coloured banners, a fountain and stone "
                           "planters, a polished marble floor and a nave open to the sky.",
            "default_view": "nave",
            "environment_lighting": False,
            "shows": {
                "escaped": "the middle of the nave floor reflects the open sky (and the far door)",
                "offscreen": "along the bottom of the frame the floor reflects the galleries, aisle "
                             "ceilings and upper walls above the view",
                "backface": "the flat undersides of the fountain basin and the planters, seen in the "
                            "floor around them",
                "occluded": "aisle ceilings and outer walls hidden behind the columns, seen in the floor "
                            "through the arches",
                "visible": "columns, arches and walls the camera sees directly",
            },
        },
        "table-room": {
            "file": "table-room.xml",
            "description": "A 6 x 3 x 5 m room with a polished plank floor, a table with four chairs, "
                           "open windows and a door, a ceiling lamp and sun through the windows.",
            "default_view": "table",
            "environment_lighting": False,
            "shows": {
                "escaped": "the window and door openings reflected in the floor show the sky",
                "offscreen": "the ceiling and upper walls above the frame, reflected in the floor near "
                             "the camera",
                "backface": "the underside of the table top and of the chair seats (never in the "
                            "G-buffer), seen in the floor",
                "occluded": "back wall, legs and seats hidden behind the furniture, seen in the floor "
                            "under the table",
                "visible": "walls, chairs and table edges that the camera sees directly",
            },
        },
        "nave": {
            "file": "nave.xml",
            "description": "A cathedral nave in the spirit of Sibenik: two rows of pillars with arcades, "
                           "clerestory windows, a barrel vault, pews, steps with a red carpet up to an "
                           "altar platform and a polished marble floor.",
            "default_view": "aisle",
            "environment_lighting": False,
            "shows": {
                "escaped": "the apse window and the clerestory windows reflected in the floor",
                "offscreen": "the vault, clerestory and upper aisle walls above the frame, reflected "
                             "along the bottom of the view",
                "backface": "the undersides of the pew seats, seen in the floor in front of the pews",
                "occluded": "pews hidden behind the front rows, seen in the floor under the seats",
                "visible": "pillars, pews, steps and the apse wall the camera sees directly",
            },
        },
        "glossy-strips": {
            "file": "glossy-strips.xml",
            "description": "A 8 x 10 m room open on its right side and front, whose floor is six strips of "
                           "rough aluminium (GGX alpha 0.02, 0.05, 0.1, 0.2, 0.35, 0.5 from the image's left "
                           "to its right) under boxes, a pillar and two balls: the glossy truth's scene.",
            "default_view": "strips",
            "environment_lighting": False,
            "shows": {
                "escaped": "the open right side and the front: the roughest strips' lobes reach the sky",
                "offscreen": "the ceiling and upper walls above the frame, reflected along the bottom",
                "backface": "the undersides of the yellow ball and of the ceiling's edge, seen in the floor",
                "occluded": "the back wall behind the pillar and the boxes, seen in the floor beside them",
                "visible": "walls, boxes and balls that the camera also sees directly",
            },
        },
    },
}


def main():
    MESHES.mkdir(parents=True, exist_ok=True)
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    make_sky(MESHES / "sky.exr")
    make_marble(MESHES / "marble.png")
    make_planks(MESHES / "planks.png")
    WRITTEN.update({"sky.exr", "marble.png", "planks.png"})
    scene_mirror_sphere()
    scene_cornell_mirror()
    scene_atrium()
    scene_table_room()
    scene_nave()
    scene_glossy_strips()
    (SCENES / "catalog.json").write_text(json.dumps(CATALOG, indent=2) + "\n", encoding="utf-8")
    for stale in sorted(p for p in MESHES.iterdir() if p.name not in WRITTEN):
        stale.unlink()  # left over from an older version of this generator
        print(f"removed stale {stale.relative_to(REPO)}")
    for k, v in sorted(STATS.items()):
        print(f"{k:28s} {v:7d} triangles")


if __name__ == "__main__":
    main()
