"""Ray casting of the street world, one image column at a time (numpy).

Conventions: the camera is level (its y axis points straight down, world
z up), so every ray of image column u shares one horizontal direction and
differs only in slope. Each column is cast once in 2-D against the box
footprints (slab test), then every pixel of the column resolves the nearest
box whose height interval its ray crosses, or the road plane z = 0. Pixel
(u, v) is the ray through the integer image coordinates (u, v), i.e.
direction K^-1 (u, v, 1). Depth is metres along the camera z axis; sky
(nothing within ``MAX_RANGE``) has depth 0. Shading is Lambertian under a
fixed sun, identical in every frame; textures are functions of the world
point (see :mod:`savo.synth.noise`), plus mild seeded sensor noise.
"""

from __future__ import annotations

import numpy as np

from savo.synth import noise as nz
from savo.synth.world import (BUILDING, CANOPY, CAR, CRATE, LANE, PAVEMENT, POLE, ROAD, ROAD_HALF,
                              TRUNK, World)

MAX_RANGE = 150.0       # horizontal range of the rays, m; beyond is sky
SUN = np.array([0.35, 0.5, 0.79]) / np.linalg.norm([0.35, 0.5, 0.79])
NOISE_SIGMA = 1.0       # sensor noise, grey levels (of 255)


def _column_hits(world: World, C: np.ndarray, Dn: np.ndarray, s_top: np.ndarray):
    """2-D slab test of every column ray against the boxes near the camera, sorted by entry distance.

    Returns box indices (W, K), entry/exit distances (W, K) (inf where none),
    and the entry axis (W, K) (0: face across the heading, 1: face along it).
    """
    rel = world.box_c - C[:2]
    radius = np.hypot(world.box_h[:, 0], world.box_h[:, 1])
    dist = np.hypot(rel[:, 0], rel[:, 1])
    fwd = Dn.mean(0)
    near = (dist - radius < MAX_RANGE) & (rel @ fwd > -radius - 1.0)
    idx = np.nonzero(near)[0]
    cs = world.box_cs[idx]
    a1, a2 = cs, np.stack([-cs[:, 1], cs[:, 0]], 1)
    o = C[:2] - world.box_c[idx]
    o1 = (o * a1).sum(1)
    o2 = (o * a2).sum(1)
    d1 = Dn @ a1.T                                    # (W, N)
    d2 = Dn @ a2.T
    h1, h2 = world.box_h[idx, 0], world.box_h[idx, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = 1.0 / np.where(np.abs(d1) < 1e-12, 1e-12, d1)
        r2 = 1.0 / np.where(np.abs(d2) < 1e-12, 1e-12, d2)
        ta, tb = (-h1 - o1) * r1, (h1 - o1) * r1
        tc, td = (-h2 - o2) * r2, (h2 - o2) * r2
    in1, out1 = np.minimum(ta, tb), np.maximum(ta, tb)
    in2, out2 = np.minimum(tc, td), np.maximum(tc, td)
    tin = np.maximum(in1, in2)
    tout = np.minimum(out1, out2)
    axis = (in2 > in1).astype(np.int8)
    hit = (tin < tout) & (tin > 0.05) & (tin < MAX_RANGE)
    tin = np.where(hit, tin, np.inf)
    order = np.argsort(tin, axis=1, kind="stable")
    kmax = max(1, int(hit.sum(1).max()) if hit.size else 1)
    order = order[:, :kmax]
    tin = np.take_along_axis(tin, order, 1)
    tout = np.take_along_axis(tout, order, 1)
    axis = np.take_along_axis(axis, order, 1)
    boxes = idx[order] if idx.size else np.zeros_like(order)
    # a box standing on the ground and taller than the highest ray of the column at its entry hides all behind it
    z = world.box_z[boxes]
    block = np.isfinite(tin) & (z[..., 0] <= 0) & (z[..., 1] >= C[2] + s_top[:, None] * tin)
    first = np.where(block.any(1), block.argmax(1), kmax - 1)
    keep = np.arange(kmax)[None] <= first[:, None]
    tin = np.where(keep, tin, np.inf)
    k = max(1, int((np.isfinite(tin)).sum(1).max()))
    return boxes[:, :k], tin[:, :k], tout[:, :k], axis[:, :k]


def cast(world: World, T_w_c: np.ndarray, K: np.ndarray, size: tuple[int, int]):
    """Geometry of one view: (t, box, face, slope, Dn, L) per pixel; t = horizontal distance (inf = sky).

    face: 0/1 side face across/along the box heading, 2 top or bottom, 3 road plane.
    """
    W, H = size
    R, C = T_w_c[:3, :3], T_w_c[:3, 3]
    if abs(R[2, 1] + 1.0) > 1e-9:
        raise ValueError("the synthetic renderer needs a level camera (camera y = world -z)")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xu = (np.arange(W) - cx) / fx
    yv = (np.arange(H) - cy) / fy
    Dh = xu[:, None] * R[:2, 0][None] + R[:2, 2][None]      # (W, 2) horizontal direction per column
    L = np.hypot(Dh[:, 0], Dh[:, 1])
    Dn = Dh / L[:, None]
    slope = -yv[:, None] / L[None, :]                        # (H, W) dz per horizontal metre
    boxes, tin, tout, axis = _column_hits(world, C, Dn, slope[0])
    best = np.full((H, W), np.inf, np.float32)
    box = np.full((H, W), -1, np.int64)
    face = np.full((H, W), 3, np.int8)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv_s = (1.0 / slope).astype(np.float32)          # +-inf on a row exactly at the horizon
        up = (slope > 0)[:, :1]                           # (H, 1): the sign of the slope is per row
        level = (slope == 0)[:, :1]
        tin32, tout32 = tin.astype(np.float32), tout.astype(np.float32)
        for k in range(tin.shape[1]):
            z = world.box_z[boxes[:, k]] - C[2]
            live = np.isfinite(tin[:, k])
            if not live.any():
                continue
            # rows whose rays can cross the box: slopes through the corners of its (t, z) rectangle
            tk, to = tin[live, k], np.minimum(tout[live, k], 1e9)
            corner = np.stack([z[live, 0] / tk, z[live, 0] / to, z[live, 1] / tk, z[live, 1] / to])
            span = L[live] * fy
            r0 = max(int(np.floor((cy - corner.max(0) * span).min())) - 1, 0)
            r1 = min(int(np.ceil((cy - corner.min(0) * span).max())) + 2, H)
            if r0 >= r1:
                continue
            rows = slice(r0, r1)
            A, B = z[:, 0].astype(np.float32)[None], z[:, 1].astype(np.float32)[None]
            # z-slab entry/exit distances: rising rays meet z0 first, falling rays z1
            inv = inv_s[rows]
            lo = np.where(up[rows], A * inv, B * inv)
            hi = np.where(up[rows], B * inv, A * inv)
            if level[rows].any():
                inside = (A <= 0) & (B >= 0)
                lo = np.where(level[rows], np.where(inside, -np.inf, np.inf), lo)
                hi = np.where(level[rows], np.inf, hi)
            t_in = tin32[:, k][None]
            th = np.maximum(t_in, lo)
            ok = (th <= np.minimum(tout32[:, k][None], hi)) & (th < best[rows])
            best[rows] = np.where(ok, th, best[rows])
            box[rows] = np.where(ok, boxes[:, k][None], box[rows])
            face[rows] = np.where(ok, np.where(lo > t_in, 2, axis[:, k][None]), face[rows])
        best = best.astype(np.float64)
        tg = np.where(slope < 0, -C[2] / slope, np.inf)
    ground = (tg < best) & (tg < MAX_RANGE)
    best = np.where(ground, tg, best)
    box = np.where(ground, -1, box)
    face = np.where(ground, 3, face)
    return best, box, face, slope, Dn, L


def _shade(world: World, P: np.ndarray, box: np.ndarray, face: np.ndarray, fp: np.ndarray,
           normal: np.ndarray) -> np.ndarray:
    """Albedo (…, 3) of surface points P (…, 3) from their material and texture."""
    n_pix = P.shape[0]
    col = np.zeros((n_pix, 3), np.float32)
    mat = np.where(box >= 0, world.box_mat[np.maximum(box, 0)], ROAD)
    # in-face coordinates: horizontal coordinate along the face, and z (top faces: both local axes)
    bc = world.box_c[np.maximum(box, 0)]
    cs = world.box_cs[np.maximum(box, 0)]
    rel = P[:, :2] - bc
    l1 = rel[:, 0] * cs[:, 0] + rel[:, 1] * cs[:, 1]
    l2 = -rel[:, 0] * cs[:, 1] + rel[:, 1] * cs[:, 0]
    a = np.where(face == 0, l2, l1)
    b = np.where(face == 2, l2, P[:, 2])
    base = world.box_color[np.maximum(box, 0)]
    bid = world.box_id[np.maximum(box, 0)]
    z = P[:, 2]

    m = mat == ROAD
    if m.any():
        s, d = world.road_coords(P[m, :2])
        f = fp[m]
        ad = np.abs(d)
        tex = 0.30 + nz.fbm(s, d, f, world.seed, 0.7, 5) * 0.25 + nz.fbm(d, s, f, world.seed + 1, 6.0, 3) * 0.2
        road = ad < ROAD_HALF
        dash = nz.band(d, -0.08, 0.08, f) * nz.periodic_band(s, 9.0, 0.0, 3.0, f)
        line = nz.band(ad, LANE - 0.06, LANE + 0.06, f)
        mark = np.clip(dash + line, 0, 1) * road
        asphalt = np.stack([tex, tex, tex * 1.03], 1)
        grass = np.stack([0.22 + tex * 0.4, 0.35 + tex * 0.5, 0.12 + tex * 0.2], 1)
        c = np.where(road[:, None], asphalt, grass)
        col[m] = c * (1 - mark[:, None]) + np.array([0.85, 0.85, 0.8], np.float32) * mark[:, None]

    m = mat == BUILDING
    if m.any():
        aa, zz, f, sd = a[m], b[m], fp[m], bid[m]
        storey = 3.2
        win = (nz.periodic_band(zz, storey, 0.9, 2.3, f) * nz.periodic_band(aa + (sd % 7) * 0.37, 2.8, 0.6, 1.9, f)
               * nz.band(zz, 0.8, world.box_z[box[m], 1] - 0.6, f))
        course = 1 - 0.35 * nz.periodic_band(zz, 0.3, 0.0, 0.04, f)
        brick = 1 + nz.fbm(aa, zz, f, 11 + world.seed, 0.4, 5) * 0.6 + nz.fbm(aa, zz + 17.0, f, 3, 3.3, 3) * 0.35
        wall = base[m] * (brick * course)[:, None]
        glass = np.array([0.12, 0.16, 0.22], np.float32) * (1 + nz.fbm(aa, zz, f, 5, 0.8, 3))[:, None]
        col[m] = wall * (1 - win[:, None]) + glass * win[:, None]

    for mid, scale, fq in ((PAVEMENT, 0.4, 1.0), (CAR, 0.25, 1.5), (POLE, 0.3, 2.0), (TRUNK, 0.6, 3.0),
                           (CANOPY, 0.9, 1.2), (CRATE, 0.5, 2.0)):
        m = mat == mid
        if not m.any():
            continue
        aa, bb, f = a[m], b[m], fp[m]
        tex = 1 + nz.fbm(aa, bb, f, int(mid) * 17 + world.seed, fq, 5) * scale
        c = base[m] * tex[:, None]
        if mid == PAVEMENT:
            tiles = 1 - 0.3 * np.maximum(nz.periodic_band(aa, 0.6, 0, 0.04, f), nz.periodic_band(bb, 0.6, 0, 0.04, f))
            kerb = (face[m] != 2)[:, None]
            c = np.where(kerb, c * 1.25, c * tiles[:, None])
        elif mid == CRATE:
            c = c * (1 - 0.35 * nz.periodic_band(z[m], 0.25, 0, 0.05, f))[:, None]
        elif mid == CAR:
            glass = (z[m] > 1.0) & (face[m] != 2)
            c = np.where(glass[:, None], c * 0.4 + 0.05, c)
        col[m] = c
    light = 0.55 + 0.45 * np.clip(normal @ SUN, 0, 1)
    return np.clip(col * light[:, None].astype(np.float32), 0, 1)


def _sky(ray: np.ndarray, seed: int) -> np.ndarray:
    """Sky colour (…, 3) of world ray directions: a gradient with clouds (points at infinity)."""
    up = np.clip(ray[:, 2], 0.03, 1.0)
    px, py = ray[:, 0] / up * 40.0, ray[:, 1] / up * 40.0
    cloud = np.clip(nz.value_noise(px, py, 0.02, seed) * 0.7 + nz.value_noise(px, py, 0.06, seed + 1) * 0.3
                    - 0.45, 0, 1) * 1.6
    blue = np.stack([0.55 - 0.25 * up, 0.7 - 0.2 * up, 0.95 - 0.05 * up], 1).astype(np.float32)
    return np.clip(blue * (1 - cloud[:, None]) + 0.92 * cloud[:, None], 0, 1)


def render_view(world: World, T_w_c: np.ndarray, K: np.ndarray, size: tuple[int, int],
                noise_seed: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Render one view: RGB uint8 (H, W, 3) and depth float32 (H, W), metres along z, 0 = sky.

    ``noise_seed`` seeds the sensor noise (None: no noise).
    """
    W, H = size
    t, box, face, slope, Dn, L = cast(world, T_w_c, K, size)
    C = T_w_c[:3, 3]
    sky = ~np.isfinite(t)
    hit = ~sky
    tt = t[hit]
    cols = np.broadcast_to(np.arange(W)[None], (H, W))[hit]
    P = np.empty((tt.size, 3))
    P[:, 0] = C[0] + tt * Dn[cols, 0]
    P[:, 1] = C[1] + tt * Dn[cols, 1]
    P[:, 2] = C[2] + tt * slope[hit]
    ray = np.stack([np.broadcast_to(Dn[None, :, 0], (H, W)), np.broadcast_to(Dn[None, :, 1], (H, W)), slope], -1)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    bx, fc = box[hit], face[hit]
    cs = world.box_cs[np.maximum(bx, 0)]
    r = ray[hit]
    n = np.zeros((tt.size, 3))
    n[:, :2] = np.where((fc == 0)[:, None], cs, np.stack([-cs[:, 1], cs[:, 0]], 1))
    n[fc >= 2] = [0.0, 0.0, 1.0]
    n *= -np.sign((n * r).sum(1, keepdims=True) + 1e-12)     # face the camera
    depth = np.zeros((H, W), np.float32)
    depth[hit] = (tt / L[cols]).astype(np.float32)
    cosi = np.abs((n * r).sum(1))
    fp = (depth[hit] / K[0, 0] / np.maximum(cosi, 0.08)).astype(np.float32)
    img = np.empty((H, W, 3), np.float32)
    img[hit] = _shade(world, P, bx, fc, fp, n)
    img[sky] = _sky(ray[sky], world.seed)
    img *= 255.0
    if noise_seed is not None:
        img += np.random.default_rng(list(noise_seed)).normal(0.0, NOISE_SIGMA, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), depth
