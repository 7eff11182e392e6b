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

.. --- layers (per-pixel thickness, second depth layer) ---

Per-pixel thickness and a second depth layer (every method)
-----------------------------------------------------------
``thickness_mode="constant"`` (default): every thickness test of the marches
uses ``thickness``. ``"backface"``: the test at pixel ``(r, c)`` uses that
pixel's own thickness ``T[r, c] = back[r, c] - scene[r, c]``, ``back`` being
``GBuffer.back_depth`` (the nearest back face behind the visible surface;
``"ndc"``: ``camera.window_depth(-back_depth)``), clamped at 0, and
``thickness`` where ``back_depth`` is +inf (no back face behind: an open
surface) or the pixel is background (Babylon.js and three.js take it from a
back-face depth pass). The pixel is the one whose depth the test compares:
``screen``/``view``: the pixel of the refined sample ``hi``; ``dda``: the
sample's (``behind`` is ``lo > scene + T``); ``hiz``: the mip-0 pixel of the
wall read; ``linear``: the nearest texel of the final point (both
``penetration`` and ``distance`` compare with ``T``).

``layers=2`` also tests the G-buffer's second layer (``GBuffer.second_depth``:
the nearest front-facing surface behind the visible one; ``"ndc"``: its window
depth; +inf where there is none), with the constant ``thickness``:
``delta2 = ray - second`` at the same pixel. A march sample that is behind
layer 1 and gives no layer-1 hit hits layer 2 where
``0 <= delta2 <= thickness``; no refinement, the hit is the sample itself:

- ``screen``/``view``: a march sample with ``delta >= 0`` and not
  ``near_origin`` that is not accepted as a layer-1 hit (still behind, or its
  refinement rejected for thickness);
- ``dda``: a sample that is behind (``lo > scene + T``); it hits layer 2 where
  ``[lo, hi]`` meets ``[second, second + thickness]``;
- ``hiz``: a mip-0 wall read that is not a layer-1 hit;
- ``linear``: the final point of a crossing rejected for thickness (reason
  ``thickness`` today), tested once.

A layer-2 hit ends the march with reason ``hit``; its colour is
``GBuffer.second_color`` at its pixel. In front of layer 1 the ray is in front
of layer 2 too (``second >= scene``), so nothing else changes: with
``layers=1`` and ``thickness_mode="constant"`` the outputs are bit for bit
those of the methods above. Either option needs its G-buffer layers
(``ssrtruth render --layers 2``).

.. --- end layers ---

.. --- dda (McGuire & Mara 2014) ---

``dda`` — McGuire & Mara 2014 (JCGT 3(4)): perspective-correct DDA over pixels
------------------------------------------------------------------------------
The common set-up clips the ray to the near plane (``L``, ``E``). Project ``P``
and ``E`` with ``camera.project``: ``(x0, y0)``, ``(x1, y1)``; ``k0 = 1 / -P.z``,
``k1 = 1 / -E.z`` (McGuire's ``k = 1 / w``; his ``Q = X k`` also interpolates
linearly, and ``Q.z = -1`` under an OpenGL projection, so the ray's linear
depth at a screen point is ``1 / k``). ``D = max(|x1 - x0|, |y1 - y0|, 1e-6)``.
A march parameter ``u`` counts pixels along the major axis (McGuire permutes
x and y so that the loop steps along it): with the per-pixel increments
``dx = (x1 - x0) / D``, ``dy = (y1 - y0) / D`` (the major one is +-1 exactly)
and ``dk = (k1 - k0) / D``, ``x = x0 + u dx``, ``y = y0 + u dy``,
``k = k0 + u dk``, the view point ``(P k0 + u (E k1 - P k0) / D) / k``; the ray's
depth ``ray(u)`` is ``1 / k`` (``"ndc"``: ``camera.window_depth(-1 / k)``).
Points are evaluated from ``u``, not accumulated (McGuire's ``P += dP``): the
same points in exact arithmetic, and float32 and float64 stay together.

March sample ``k`` (``k = 1, 2, ...``) sits at ``u = (k + o) stride + SCREEN_PHASE``
with the per-pixel offset ``o = jitter * DDA_JITTER_PATTERN[i % 4][j % 4] / 16``
(a 4x4 ordered-dither matrix: deterministic, exact in float32; McGuire
jitters by a fraction of a stride to turn banding into noise). The third of a
pixel keeps samples and bisection midpoints (dyadic fractions of a stride) off
pixel borders along the major axis, as for ``screen``. The origin's own pixel
(``u = 0``) is not sampled: its depth is the origin's own. Each sample covers
the ray's depth range over its step, ``u - stride / 2`` to
``min(u + stride / 2, D)`` (McGuire's ``rayZMin, rayZMax``: pixels as solid
voxels): from ``z_prev`` to ``z_next = ray(min(u + stride / 2, D))``,
``z_prev`` being the previous sample's ``z_next`` (carried over, as McGuire
does), for the first sample ``ray(u - stride / 2)``. (McGuire starts from the
origin's own depth, which a ray leaving a plane along it meets again at the
plane's next pixels.) ``lo, hi`` are their minimum and maximum. The ray is
*in front* of the sample's pixel when ``hi < scene``, *behind* it when
``lo > scene + thickness``, and *meets* it otherwise (``[lo, hi]`` intersects
``[scene, scene + thickness]``: McGuire's ``zThickness`` test)::

    k = 0, b = 0, hit = False, front = True, z_prev = ray((1 + o) stride + SCREEN_PHASE - stride / 2)
    loop:
        k += 1; u = (k + o) stride + SCREEN_PHASE
        if k > max_steps: stop (no hit, reason budget)
        if u > D: stop (no hit, reason end)
        sample u; if off-screen: stop (no hit, reason offscreen)
        z_next = ray(min(u + stride / 2, D)); lo, hi = min, max(z_prev, z_next); z_prev = z_next
        if near_origin(u) or hi < scene: front = True; continue    # in front
        if lo > scene + thickness: front = False; continue          # behind the surface
        u_hit = u                                                    # meets it: a hit
        if stride > 1:                                               # McGuire's optional refinement
            lo_u, hi_u, found = u - stride, min(u + stride / 2, D), False   # the step before to this one's end
            repeat binary_steps times:
                b += 1; mid = (lo_u + hi_u) / 2; sample mid
                if off-screen(mid) or ray(mid) >= scene(mid):            # behind (off-screen counts as behind)
                    hi_u = mid; found = found or not off-screen(mid)
                else: lo_u = mid
            if found: u_hit = hi_u          # the first point behind the depth buffer; else the sample itself
        stop (hit at u_hit, reason hit)
    if no hit and not front: reason thickness   # ended behind a surface thicker than `thickness`
    if no hit: k -= 1                           # the last step only found the end; it read no depth

``near_origin``, the hit's report (with ``u_hit`` for ``s_hit``), the
confidence and ``L <= 0`` are as for the thesis's marches. ``stride`` and
``jitter`` are used by ``dda`` only; ``binary_steps`` only where ``stride > 1``
(at one pixel a step the sample already is the hit's pixel).

.. --- end dda ---

.. --- hiz (FidelityFX SSSR, Uludag 2014) ---

``hiz`` — hierarchical min-depth traversal (AMD FidelityFX SSSR, Uludag 2014)
------------------------------------------------------------------------------
The screen segment, ``k(s) = k0 + s (k1 - k0)``, the ray's linear depth
``1 / k(s)`` and the view-space point are the ``screen`` method's; ``s`` is in
[0, 1]. ``dx = x1 - x0``, ``dy = y1 - y0``, ``dk = k1 - k0``.

The pyramid (:func:`ssrtruth.kernels.pyramid.min_depth_pyramid`): ``hiz_levels``
levels of *linear* depth, background ``+inf``, whatever ``depth`` says (the
minimum is the nearest surface, and linear depth keeps the cell crossing and
the depth-plane intersection exact in ``k``). Level 0 is ``linear_depth``
(H x W); texel ``(r, c)`` of level ``l`` is the minimum of level ``l - 1``'s
texels ``(2r .. 2r+1, 2c .. 2c+1)`` that exist: ``ceil(H / 2^l) x
ceil(W / 2^l)`` texels, each the minimum over its whole footprint
``[r 2^l, (r+1) 2^l) x [c 2^l, (c+1) 2^l)`` of pixels, so odd sizes lose no
pixel and every level's cells have edges at multiples of ``2^l`` pixels.
``hiz_levels`` may be at most ``hiz_level_limit(W, H) = 1 +
ceil(log2(max(W, H)))`` (the level whose one texel covers the image).

``cell(s, l)``: ``(floor(x(s) / 2^l), floor(y(s) / 2^l))``; ``zmin`` its
texel at level ``l``. ``exit(s, l)``: where the ray leaves that cell, just
past its far edges, ``min(tx, ty)`` with ``tx = ((cx + (dx >= 0)) 2^l + e -
x0) / dx`` (``e = +HIZ_CROSS_EPSILON`` for ``dx >= 0``, else ``-``; ``tx = inf``
for ``dx = 0``), ``ty`` likewise: the 0.005 px overshoot is FidelityFX's
``uv_offset``; it puts the next position inside the next cell, never on an
edge (origins are pixel centres, never on an edge either).
``plane(zmin)``: where the ray's depth reaches ``zmin``, ``(1 / zmin - k0) / dk``
for rays away from the camera (``dk < 0``), ``inf`` otherwise (FidelityFX
ignores the depth plane for rays towards the camera, which can only meet a
cell's surface through its sides). *behind*: ``1 / k(s) >= zmin``::

    k = 0 (depth reads), level = 0, front = True, hit = False
    s = exit(0, 0)                           # FidelityFX's InitialAdvanceRay: leave the origin's pixel
    if s > 1: stop (no hit, reason end); if off-screen(s): stop (no hit, reason offscreen)
    loop:
        k += 1; read zmin of cell(s, level) at level
        if level == 0 and near_origin(s):    # self-intersection guard: cross the pixel
            front = True; s = exit(s, 0)
        elif behind:
            if level > 0: level -= 1; (s unchanged)                   # descend
            else:                            # entered the pixel behind its surface
                delta = ray - scene at s (as ``screen``; ``"ndc"``: window depths)
                if front and delta <= thickness: stop (hit at s, reason hit)
                front = False; s = exit(s, 0)                       # passed behind it: next pixel, mip 0
        else:                                # in front of every pixel of the cell
            front = True; sp = plane(zmin); se = exit(s, level)
            if min(sp, se) > 1: stop (no hit, reason end)            # ends in front, inside the cell
            if sp < se:
                if level == 0:                       # meets the surface inside the pixel (or within
                    if off-screen(sp): stop (no hit, reason offscreen)  # the overshoot past its edge)
                    stop (hit at sp, reason hit)
                s = sp; level -= 1                                   # meets the cell's minimum: descend
            else: s = se; level = min(level + 1, hiz_levels - 1)     # skipped the cell: ascend
        if s moved: if s > 1: stop (no hit, reason end); if off-screen(s): stop (no hit, reason offscreen)
        if k >= max_steps: stop (no hit, reason budget)
    if no hit and not front: reason thickness

``k`` counts depth reads (any level), so ``max_steps`` is the iteration budget
(FidelityFX's ``max_traversal_intersections``, 128 in its sample) and compares
with the other methods' step counts as depth-buffer samples; ``b = 0`` (the
cell crossing is exact: no bisection, ``binary_steps`` is unused). The hit's
report is the ``screen`` method's at ``s_hit``.

Known failure cases and what this specification does about them: a ray
behind a surface (passed under an object thicker than ``thickness``) is behind
every coarser minimum too, so it crosses pixel by pixel at mip 0, at the cost
of a linear march, and may hit again only once back in front (``front``), as
``screen``; rays towards the camera use only the cells' sides (no depth
plane, as FidelityFX; Uludag traces them linearly instead) and skip freely
while in front of a min-depth pyramid (a max-depth one would make them fall
back to mip 0); ``near_origin`` pixels are crossed at mip 0 without ascending
(FidelityFX rejects hits within 2 px instead); the cross epsilon keeps every
step strictly forward, so the traversal cannot stall on an edge.

.. --- end hiz ---

.. --- linear (Bevy, h3r2tic) ---

``linear`` — Bevy's depth raymarch (``bevy_pbr`` ``ssr/raymarch.wgsl``, a port of h3r2tic's ``raymarch.hlsl``)
------------------------------------------------------------------------------------------------------------
Linear steps over the whole screen-space ray, then bisection, then one secant
step, against the depth buffer sampled twice (bilinear and nearest). As Bevy's
``ScreenSpaceReflections`` runs it (``march_behind_surfaces = false``,
``use_sloppy_march = false``); its defaults: ``linear_steps`` 16,
``linear_exponent`` 1, ``bisection_steps`` 4, ``use_secant``, thickness 0.25
(Bevy 0.14-0.17: 10 linear and 5 bisection steps, jitter off).

*The segment.* The common set-up's ``P``, ``E`` project to ``(x0, y0)``,
``(x1, y1)``, ``k0 = 1 / -P.z``, ``k1 = 1 / -E.z`` (``k`` is linear in screen
space; Bevy marches its NDC point, whose reverse-Z ``z = near k`` is the same
line). The segment is clipped to the screen as Bevy clips its NDC ray to
``|x|, |y| <= 1``: ``c = min(1, cx, cy)`` with ``cx = (W - x0) / dx`` for
``dx = x1 - x0 >= 0`` (``+inf`` where ``dx = 0``), ``-x0 / dx`` for ``dx < 0``,
likewise ``cy`` with ``H``. The march parameter ``t`` in [0, 1] runs over the
clipped segment: ``x = x0 + t Dx``, ``y = y0 + t Dy``, ``k = k0 + t Dk`` with
``Dx = c dx``, ``Dy = c dy``, ``Dk = c (k1 - k0)``; the view-space point is
``(P k0 + t c (E k1 - P k0)) / k``. The number of linear steps is
``N = max(2, min(linear_steps, floor(sqrt(Dx^2 + Dy^2))))`` (Bevy: at least
one pixel a step, at least 2 steps).

*The depth test at t* (Bevy's ``depth_raymarch_distance_fn_evaluate``). The
depth texture ``T`` holds the inverse linear depth ``1 / linear_depth`` (0 on
background) with ``depth="linear"``: what Bevy's reverse-Z, infinite-far depth
buffer holds up to the factor ``near``, so that its bilinear filter mixes the
same quantity; with ``depth="ndc"`` it holds the window depth (1 on
background), as a GL depth buffer would. Bilinear: ``u = x - 0.5``,
``v = y - 0.5``, ``c0 = floor(u)``, ``r0 = floor(v)``, ``fu = u - c0``,
``fv = v - r0``, the four texels at rows ``r0, r0 + 1`` and columns
``c0, c0 + 1`` each clamped into the image (``ClampToEdge``), ``top = T00 + fu
(T01 - T00)``, ``bottom = T10 + fu (T11 - T10)``, ``Tb = top + fv (bottom -
top)`` (exact float weights; GPUs quantise them to 8 bits). Nearest: ``Tn`` at
row ``floor(y)``, column ``floor(x)``, clamped likewise. Scene depths
``Db, Dn = 1 / Tb, 1 / Tn`` (``+inf`` for 0) with ``"linear"``, ``Tb, Tn`` with
``"ndc"``; the ray's depth ``Dr = 1 / k`` (``"ndc"``: ``camera.window_depth(-1 / k)``).
``distance = max(Db, Dn) (1 + 2e-6) - Dr`` (Bevy's relative bias) and
``penetration = Dr - min(Db, Dn)``. The ray is *behind* when ``distance < 0``:
below both the smooth (bilinear) and the blocky (nearest) surface.

*The march* (Bevy's ``hybrid_root_finder_find_root``), with the per-pixel
jitter ``j`` (below) and ``e = linear_exponent``::

    lo_t = 0, hi_t = 1, lo = (distance 0), hi = (distance 0), found = False
    for n = 0 .. N - 1:                                   # linear steps
        t = ((n + j) / N) ** e; sample t                  # k = n + 1 march steps
        if distance(t) < 0: hi_t, hi = t, sample; found = True; break
        lo_t, lo = t, sample
    if found:
        repeat bisection_steps times:                     # b += 1 each
            mid = (lo_t + hi_t) / 2; sample mid
            if distance(mid) < 0: hi_t, hi = mid, sample  else: lo_t, lo = mid, sample
        hit_t, best = hi_t, hi
        if use_secant:                                    # b += 1
            w = lo.distance / (lo.distance - hi.distance)
            t = lo_t (1 - w) + hi_t w; sample t
            if |distance(t)| < 0.9 lo.distance: hit_t, best = t, sample
        hit if best.penetration < thickness and best.distance < thickness

``** e`` is skipped (the identity) for ``e = 1``. The secant step is skipped,
and not counted, where ``w`` is not a number (``lo`` saw only background:
``lo.distance = +inf``); Bevy would sample its depth buffer at a NaN texture
coordinate there. Only the first crossing is examined: a rejected one ends
the march (``march_behind_surfaces = false``).

*Ends.* ``HIT``; ``THICKNESS`` where a crossing was found and rejected;
otherwise ``OFFSCREEN`` where the segment was clipped by the screen
(``c < 1``), ``END`` where it reached ``E``. The linear steps always cover
the whole ray, so ``BUDGET`` never occurs; ``max_steps`` and
``min_hit_distance`` are not used (Bevy has neither). ``L <= 0``: 0 steps,
``END``. March steps ``k`` count the linear samples, refinement steps ``b``
the bisection and secant samples. A hit reports the screen point and the
view-space point at ``hit_t`` and the confidence below, as the other marches.

*Jitter* (``linear_jitter``). Bevy jitters the first step by ``j`` of a step
(``j = 1``: none). With ``linear_jitter`` (default), ``j`` is Bevy's
procedural noise at frame 0 (its fallback without the blue-noise texture):
``state = (col * 2131358057) ^ (row * 3416869721)`` (uint32, wrapping;
pixel column and row from the top), three draws of PCG ``rand_f``
(``state = state * 747796405 + 2891336453``; ``word = ((state >> ((state >>
28) + 4)) ^ state) * 277803737``; ``float32((word >> 22) ^ word) *
float32(bits 0x2f800004)``), ``j`` the third (the first two sample Bevy's GGX
lobe). Without it, ``j = 1``.

*Where we differ from Bevy.* View space is OpenGL's and depths are linear
metres (``thickness`` is in metres as Bevy's, which divides it by ``near`` to
compare in its ``1 / near``-scaled depth: the same test). Bevy marches to the
frustum's exit with an infinite far plane; we march to ``E`` (``max_distance``,
default the camera's far plane, which is clipped to the scene's extent) and
clip at ``NEAR_CLIP_MARGIN * near`` rather than ``near``. Mirror rays only:
Bevy's GGX sampling, its roughness window (SSR fades in between perceptual
roughness 0.08 and 0.12, so it skips perfect mirrors) and its colour
filtering are not part of the march; the colour is fetched at pixel
``(floor(y), floor(x))``, clamped into the image (a hit at ``t = 1`` may lie
on the screen's edge, ``x = W``).

.. --- end linear ---

Glossy modes (``glossy``, on pixels with roughness ``alpha > 0``; mirror pixels
are traced as above in every mode; pixels with ``alpha > roughness_cutoff``
are not traced):

.. --- begin glossy ---
``mip`` (Godot, HDRP "approximation", Unreal; Uludag's cone, GPU Pro 5):
1. March the mirror ray as the method does.
2. Cone half-angle ``theta = 0.5 acos(0.244 ** (1 / (n + 1)))`` (half
   Uludag's lobe opening) with the Blinn-Phong exponent
   ``n = 2 / alpha^2 - 2`` (Walter et al.), alpha clamped to [0, 1]: 0 at
   ``alpha = 0``, 38 degrees at ``alpha = 1``.
3. Footprint at the hit: the circle inscribed in the cone's isosceles
   triangle of height ``l`` (the screen distance from the pixel's centre to
   the hit), diameter ``d = 2 l t (sqrt(1 + t^2) - t)``, ``t = tan(theta)``
   (Uludag's incircle); level ``clamp(log2(max(d, 1)), 0, levels - 1)``,
   ``levels`` of :func:`hiz_level_limit`.
4. Fetch trilinearly from the mean-colour pyramid of the G-buffer's colour
   (level ``l``: the mean of each ``2^l``-pixel block that exists, texel
   centres at ``(c + 0.5) 2^l``, clamped at the edges); the confidence stays
   the mirror hit's edge fade.

``stochastic`` (HDRP "PBR accumulation", FidelityFX SSSR, Bevy), per pixel:
1. ``K = glossy_rays`` uniform pairs ``(u1, u2)_k = frac(((k + 0.5) / K,
   (k g mod K) / K) + (s1, s2))``: a rank-1 lattice (``g`` the integer
   nearest ``K / phi`` coprime with ``K``) rotated by
   ``s1 = h >> 8 / 2^24``, ``s2 = pcg(h) >> 8 / 2^24``,
   ``h = pcg(pixel ^ pcg(glossy_seed))`` (Jarzynski & Olano's PCG hash).
2. A GGX visible normal ``m_k`` of ``(u1, u2)_k`` for the view direction
   ``wo = -normalize(P)`` in the shading normal's frame (Heitz 2018, listing 1;
   the frame of Duff et al. 2017); the ray mirrors the view ray about ``m_k``.
3. Weight ``w_k = G1(wi_k) = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta_i))``
   (Smith, GGX: the visible-normal sample's weight without Fresnel, as
   engines resolve; the glossy truth weights by the BSDF's own ``F G1``), 0
   where ``wi_k`` or ``wo`` is below the surface.
4. March each ray as the method does; ``f_k`` its confidence (edge fade), 0
   without a hit.
5. ``color = sum(w f c) / sum(w f)``, ``confidence = sum(w f) / sum(w)``;
   the hit geometry is that of the ray with the largest ``w f`` (none if no
   ray hit with ``w f > 0``: then the end reason of the heaviest such ray,
   ``offscreen`` for a hit faded to 0 at the screen's edge); the steps are
   summed.
.. --- end glossy ---

Confidence (for the ``fade`` blend): 0 without a hit, else
``min(1, e / (edge_fade * min(W, H)))`` where ``e = min(x, W - x, y, H - y)`` is
the hit's distance to the nearest screen edge in pixels (the thesis's edge
fade); ``edge_fade = 0`` gives 1 for every hit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from .exceptions import InputError

__all__ = ["SSRParams", "DEPTH_MODES", "GLOSSY_MODES", "NEAR_CLIP_MARGIN", "SCREEN_PHASE"]

DEPTH_MODES = ("linear", "ndc")
#: ``SSRParams.glossy``'s values (:mod:`ssrtruth.glossy_ssr`).
GLOSSY_MODES = ("none", "blur", "mip", "stochastic")
NEAR_CLIP_MARGIN = 1.01
SCREEN_PHASE = 1.0 / 3.0

# dda (McGuire & Mara 2014)
#: The 4x4 ordered-dither (Bayer) matrix of the ``dda`` jitter, indexed [row % 4][column % 4];
#: entry / 16 is the pixel's offset as a fraction of ``jitter`` strides.
DDA_JITTER_PATTERN = ((0, 8, 2, 10), (12, 4, 14, 6), (3, 11, 1, 9), (15, 7, 13, 5))
__all__ += ["DDA_JITTER_PATTERN"]

# hiz (FidelityFX SSSR, Uludag 2014)
#: How far past a cell's edge (pixels) a ``hiz`` step lands: FidelityFX SSSR's ``uv_offset`` (0.005 texel).
HIZ_CROSS_EPSILON = 0.005


def hiz_level_limit(width: int, height: int) -> int:
    """Most ``hiz`` pyramid levels for a ``width`` x ``height`` image: ``1 + ceil(log2(max(W, H)))``,
    the level whose one texel covers the whole image (coarser ones would repeat it)."""
    return 1 + (max(int(width), int(height)) - 1).bit_length()


__all__ += ["HIZ_CROSS_EPSILON", "hiz_level_limit"]

# layers (per-pixel thickness, second depth layer)
#: ``SSRParams.thickness_mode``'s values.
THICKNESS_MODES = ("constant", "backface")
#: ``SSRParams.layers``'s values.
DEPTH_LAYERS = (1, 2)
__all__ += ["THICKNESS_MODES", "DEPTH_LAYERS"]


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
    stride : float
        ``dda`` only (McGuire & Mara's ``stride``): pixels per march step along
        the ray's major screen axis, >= 1; above 1, ``binary_steps`` of
        bisection refine a hit. Default 1 (every pixel).
    jitter : float
        ``dda`` only: the largest per-pixel offset of the samples, a fraction of
        a stride in [0, 1], spread over a 4x4 ordered-dither pattern
        (:data:`DDA_JITTER_PATTERN`, so runs reproduce). Default 0.
    hiz_levels : int or None
        ``hiz`` only: levels of the min-depth pyramid (mip count, level 0 the
        depth buffer itself), between 1 (no hierarchy: a cell-by-cell march)
        and :func:`hiz_level_limit` of the image size (checked by
        :meth:`resolved`). Default ``None``: that limit (12 at 1920x1080).
        ``hiz`` counts ``max_steps`` as depth reads at any level (FidelityFX's
        ``max_traversal_intersections``).
    linear_steps : int
        ``linear`` only (Bevy's ``linear_steps``): linear steps over the whole
        screen-space ray, at most one a pixel and at least 2. Default 16 (Bevy's
        default). ``linear`` uses neither ``max_steps`` nor ``min_hit_distance``.
    linear_exponent : float
        ``linear`` only (Bevy's ``linear_march_exponent``): step ``n`` sits at
        ``((n + j) / N) ** linear_exponent`` of the ray; 1 spaces them evenly,
        larger values pack them near the origin. Default 1 (Bevy's).
    bisection_steps : int
        ``linear`` only (Bevy's ``bisection_steps``): halvings of the bracket
        once a linear step is behind the depth buffer (``binary_steps`` is the
        thesis marches' own count, default 8). Default 4 (Bevy's).
    use_secant : bool
        ``linear`` only (Bevy's ``use_secant``): one secant step after the
        bisection, kept where it lands nearer the surface. Default True.
    linear_jitter : bool
        ``linear`` only: offset the first linear step by Bevy's per-pixel
        procedural noise at frame 0 (deterministic, see the specification);
        False: no jitter (Bevy's ``jitter = 1``). Default True.
    glossy : {"none", "blur", "mip", "stochastic"}
        What every method does on pixels with roughness > 0 (GGX alpha; see
        "Glossy modes" above and :mod:`ssrtruth.glossy_ssr`): ``none`` traces
        the mirror ray (the thesis); ``blur`` the mirror ray with the resolve's
        distance blur (``--blur``, required > 0); ``mip`` the mirror ray with
        the colour fetched from a mean-colour pyramid at the cone footprint's
        level; ``stochastic`` ``glossy_rays`` GGX visible-normal rays. Default
        ``none``.
    glossy_rays : int
        ``stochastic`` only: rays per glossy pixel, 1-64. Default 4 (HDRP's
        and FidelityFX's one ray a frame, four accumulated).
    roughness_cutoff : float
        Glossy modes only: pixels with roughness (alpha) above it are not
        traced (the fallback alone), in [0, 1]. Default 1 (every pixel traced).
    glossy_seed : int
        ``stochastic`` only: seed of the per-pixel sample rotation, >= 0. Default 0.
    thickness_mode : {"constant", "backface"}
        Every method (see "Per-pixel thickness and a second depth layer"):
        ``constant`` tests ``thickness`` everywhere; ``backface`` each pixel's
        own thickness ``back_depth - depth`` (``GBuffer.back_depth``), falling
        back to ``thickness`` where no back face lies behind. Default
        ``constant``.
    layers : {1, 2}
        Every method: depth layers tested; 2 also tests the G-buffer's second
        layer behind the first (``GBuffer.second_depth``, colour
        ``second_color``) where the ray is behind layer 1 beyond its
        thickness. Default 1.
    """

    max_steps: int | None = None
    binary_steps: int = 8
    thickness: float = 0.2
    view_step: float | None = None
    max_distance: float | None = None
    depth: str = "linear"
    edge_fade: float = 0.1
    min_hit_distance: float = 2.0
    # dda (McGuire & Mara 2014)
    stride: float = 1.0
    jitter: float = 0.0
    # hiz (FidelityFX SSSR, Uludag 2014)
    hiz_levels: int | None = None
    # linear (Bevy, h3r2tic)
    linear_steps: int = 16
    linear_exponent: float = 1.0
    bisection_steps: int = 4
    use_secant: bool = True
    linear_jitter: bool = True
    # glossy modes (ssrtruth.glossy_ssr)
    glossy: str = "none"
    glossy_rays: int = 4
    roughness_cutoff: float = 1.0
    glossy_seed: int = 0
    # layers (per-pixel thickness, second depth layer)
    thickness_mode: str = "constant"
    layers: int = 1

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
        # dda (McGuire & Mara 2014)
        for name, low, high in (("stride", 1.0, 8192.0), ("jitter", 0.0, 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                bad(name, value, f"must be a number between {low:g} and {high:g}")
        # hiz (FidelityFX SSSR, Uludag 2014)
        value = self.hiz_levels
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 32):
            bad("hiz_levels", value, "must be an integer between 1 and 32")
        # linear (Bevy, h3r2tic)
        for name, low, high in (("linear_steps", 1, 1 << 16), ("bisection_steps", 0, 64)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                bad(name, value, f"must be an integer between {low} and {high}")
        value = self.linear_exponent
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 64:
            bad("linear_exponent", value, "must be a number > 0 and <= 64")
        for name in ("use_secant", "linear_jitter"):
            if not isinstance(getattr(self, name), bool):
                bad(name, getattr(self, name), "must be True or False")
        # glossy modes
        if self.glossy not in GLOSSY_MODES:
            bad("glossy", self.glossy, f"must be one of {', '.join(GLOSSY_MODES)}")
        for name, low, high in (("glossy_rays", 1, 64), ("glossy_seed", 0, (1 << 32) - 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                bad(name, value, f"must be an integer between {low} and {high}")
        value = self.roughness_cutoff
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
            bad("roughness_cutoff", value, "must be a number between 0 and 1")
        # layers (per-pixel thickness, second depth layer)
        if self.thickness_mode not in THICKNESS_MODES:
            bad("thickness_mode", self.thickness_mode, f"must be one of {', '.join(THICKNESS_MODES)}")
        if isinstance(self.layers, bool) or not isinstance(self.layers, int) or self.layers not in DEPTH_LAYERS:
            bad("layers", self.layers, f"must be {' or '.join(map(str, DEPTH_LAYERS))}")

    def resolved(self, camera) -> "SSRParams":
        """The parameters with ``None`` defaults filled in from ``camera``.

        Raises :class:`InputError` where ``hiz_levels`` exceeds what the image size allows.
        """
        # hiz (FidelityFX SSSR, Uludag 2014)
        level_limit = hiz_level_limit(camera.width, camera.height)
        if self.hiz_levels is not None and self.hiz_levels > level_limit:
            raise InputError.for_parameter("hiz_levels", self.hiz_levels, f"must be at most {level_limit} for a "
                                           f"{camera.width}x{camera.height} image (1 + ceil(log2(max(W, H))))")
        return replace(self, max_steps=self.max_steps or max(camera.width, camera.height),
                       view_step=self.view_step or camera.far / 256.0,
                       max_distance=self.max_distance or camera.far,
                       hiz_levels=self.hiz_levels or level_limit)

    def to_dict(self) -> dict:
        return asdict(self)
