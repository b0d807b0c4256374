"""Ray casting of the street world (numpy): exact depth of every pixel, then shading (:mod:`savo.synth.shade`).

Conventions: rays as :mod:`savo.synth.rays` describes them; depth in metres
along the camera z axis, 0 for sky. Casting: the terrain first
(:func:`savo.synth.terrain.ground_hit`), then the boxes: a box is a candidate
of an image column when its angular extent overlaps the column's wedge of
horizontal directions, nearest first, and a column stops collecting behind a
tall box that hides everything farther; each candidate is intersected
exactly, pixel by pixel (a 2-D slab test against the footprint, then the
bottom and top planes). Shapes: images (H, W), (H, W, 3).
"""

from __future__ import annotations

import numpy as np

from savo.synth.rays import FACE_BOTTOM, FACE_GROUND, FACE_TOP, GROUND, MAX_RANGE, SKY, Rays, camera_rays
from savo.synth.shade import shade
from savo.synth.terrain import ground_hit
from savo.synth.world import BUILDING, Boxes, World

NOISE_SIGMA = 1.0       # sensor noise, grey levels (of 255)


def _slab2d(o1, o2, d1, d2, h1, h2):
    """Entry/exit horizontal distance of rays o + t d through |l1| <= h1, |l2| <= h2, and the entry axis."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = 1.0 / np.where(np.abs(d1) < 1e-12, 1e-12, d1)
        r2 = 1.0 / np.where(np.abs(d2) < 1e-12, 1e-12, d2)
        ta, tb = (-h1 - o1) * r1, (h1 - o1) * r1
        tc, td = (-h2 - o2) * r2, (h2 - o2) * r2
    in1, in2 = np.minimum(ta, tb), np.minimum(tc, td)
    t_in = np.maximum(in1, in2)
    t_out = np.minimum(np.maximum(ta, tb), np.maximum(tc, td))
    return t_in, t_out, in2 > in1


def _candidates(boxes: Boxes, rays: Rays):
    """Candidate (column, box) pairs, nearest box first within a column, and each box's distance bounds.

    Returns (uu, bb, dmin, dmax): column and box index of every pair, and the smallest and largest
    horizontal distance from the camera to each box's footprint.
    """
    C = rays.C
    H, W = rays.dx.shape
    f = np.array([rays.dx[H // 2, W // 2], rays.dy[H // 2, W // 2]], np.float64)
    f /= np.hypot(f[0], f[1])
    lf = np.array([-f[1], f[0]])
    a1 = boxes.cs
    a2 = np.stack([-a1[:, 1], a1[:, 0]], 1)
    o = C[:2] - boxes.c
    o1, o2 = np.einsum("ij,ij->i", o, a1), np.einsum("ij,ij->i", o, a2)
    q = np.maximum(np.abs(np.stack([o1, o2], 1)) - boxes.h, 0.0)
    dmin = np.hypot(q[:, 0], q[:, 1])
    corners = np.stack([boxes.c + sx * boxes.h[:, :1] * a1 + sy * boxes.h[:, 1:] * a2
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1) - C[:2]
    front = (corners @ f > 0).any(1)
    near = np.nonzero((dmin < MAX_RANGE) & (dmin > 1e-3) & front)[0]
    near = near[np.argsort(dmin[near], kind="stable")]
    dmax = np.sqrt((corners ** 2).sum(-1)).max(1)
    none = np.zeros(0, np.int64)
    if near.size == 0:
        return none, none, dmin, dmax
    cn = corners[near]
    rel_c = boxes.c[near] - C[:2]
    phi_c = np.arctan2(rel_c @ lf, rel_c @ f)
    delta = np.arctan2(rel_c[:, None, 0] * cn[..., 1] - rel_c[:, None, 1] * cn[..., 0],
                       (rel_c[:, None] * cn).sum(-1))
    lo, hi = phi_c + delta.min(1), phi_c + delta.max(1)
    phi = np.arctan2(rays.dx * lf[0] + rays.dy * lf[1], rays.dx * f[0] + rays.dy * f[1])
    w_lo, w_hi = phi.min(0), phi.max(0)
    over = (lo[None] <= w_hi[:, None]) & (hi[None] >= w_lo[:, None])       # (W, n), boxes nearest first
    uu, kk = np.nonzero(over)
    bb = near[kk]
    # occlusion: a tall level box entered by both edge rays of a column hides everything beyond it
    t_max_in = np.zeros(uu.size)
    both = np.ones(uu.size, bool)
    for edge in (w_lo, w_hi):
        e = np.cos(edge)[uu, None] * f + np.sin(edge)[uu, None] * lf
        t_in, t_out, _ = _slab2d(o1[bb], o2[bb], np.einsum("ij,ij->i", e, a1[bb]),
                                 np.einsum("ij,ij->i", e, a2[bb]), boxes.h[bb, 0], boxes.h[bb, 1])
        both &= (t_in < t_out) & (t_in > 0)
        t_max_in = np.maximum(t_max_in, t_in)
    s_top = np.maximum(rays.slope.max(0), 0.0)
    tall = (boxes.mat[bb] == BUILDING) & (boxes.z[bb, 1] >= C[2] + s_top[uu] * t_max_in)
    block = np.full(W, np.inf)
    np.minimum.at(block, uu[both & tall], t_max_in[both & tall])
    keep = dmin[bb] <= block[uu]
    return uu[keep], bb[keep], dmin, dmax


def cast(world: World, boxes: Boxes, rays: Rays):
    """(t, box, face): horizontal distance to the first surface of every pixel (inf: sky), the box index
    (``GROUND``, ``SKY``), and the face id (see the module constants)."""
    C = rays.C
    H, W = rays.dx.shape
    t = ground_hit(world.terrain, C, rays.dx.ravel(), rays.dy.ravel(), rays.slope.ravel(), MAX_RANGE)
    box = np.where(np.isfinite(t), GROUND, SKY).astype(np.int64)
    face = np.full(H * W, FACE_GROUND, np.int8)
    if len(boxes) == 0:
        return t.reshape(H, W), box.reshape(H, W), face.reshape(H, W)
    uu, bb, dmin, dmax = _candidates(boxes, rays)
    if uu.size:
        # rows of each (column, box) pair whose slope can reach the box's height range at its distances;
        # slope falls monotonically down a column, so a flattened key sorts column by column
        zmin = boxes.z[bb, 0] - np.abs(boxes.g[bb, 0]) * boxes.h[bb, 0] - np.abs(boxes.g[bb, 1]) * boxes.h[bb, 1]
        zmax = boxes.z[bb, 1] + np.abs(boxes.g[bb, 0]) * boxes.h[bb, 0] + np.abs(boxes.g[bb, 1]) * boxes.h[bb, 1]
        lo_d, hi_d = np.maximum(dmin[bb], 0.05), np.maximum(dmax[bb], 0.05)
        s_lo = np.minimum((zmin - C[2]) / lo_d, (zmin - C[2]) / hi_d)
        s_hi = np.maximum((zmax - C[2]) / lo_d, (zmax - C[2]) / hi_d)
        key = (np.arange(W)[:, None] * 8.0 + np.clip(-rays.slope.T, -3.9, 3.9)).ravel()
        v0 = np.searchsorted(key, uu * 8.0 + np.clip(-s_hi, -3.9, 3.9), "left") - uu * H
        v1 = np.searchsorted(key, uu * 8.0 + np.clip(-s_lo, -3.9, 3.9), "right") - uu * H
        n = np.maximum(v1 - v0, 0)
        pair = np.repeat(np.arange(uu.size), n)
        row = v0[pair] + (np.arange(pair.size) - np.repeat(np.cumsum(n) - n, n))
        pix = row * W + uu[pair]
        b = bb[pair]
        ahead = t[pix] > dmin[b]                  # the ground (so far) is not nearer than the box
        pix, b = pix[ahead], b[ahead]
        th, fc = _hit_boxes(boxes, rays, C, pix, b)
        ok = np.isfinite(th)
        pix, b, th, fc = pix[ok], b[ok], th[ok], fc[ok]
        best = t.copy()
        np.minimum.at(best, pix, th)
        win = th <= best[pix]
        t = best
        box[pix[win]] = b[win]
        face[pix[win]] = fc[win]
    return t.reshape(H, W), box.reshape(H, W), face.reshape(H, W)


def _hit_boxes(boxes: Boxes, rays: Rays, C, pix, b):
    """Exact hit distance (inf: none) and face of the rays of pixels ``pix`` with boxes ``b``."""
    a1 = boxes.cs[b]
    A1x, A1y = a1[:, 0], a1[:, 1]
    ox, oy = C[0] - boxes.c[b, 0], C[1] - boxes.c[b, 1]
    o1, o2 = ox * A1x + oy * A1y, -ox * A1y + oy * A1x
    DX, DY, S = rays.dx.ravel()[pix], rays.dy.ravel()[pix], rays.slope.ravel()[pix]
    d1 = DX * A1x + DY * A1y
    d2 = -DX * A1y + DY * A1x
    t_in, t_out, ax = _slab2d(o1, o2, d1, d2, boxes.h[b, 0], boxes.h[b, 1])
    g1, g2 = boxes.g[b, 0], boxes.g[b, 1]
    top_c = boxes.z[b, 1] + g1 * o1 + g2 * o2              # plane heights along the ray: c + q t
    bot_c = boxes.z[b, 0] + g1 * o1 + g2 * o2
    qz = g1 * d1 + g2 * d2
    ez = C[2] + S * t_in
    top_e, bot_e = top_c + qz * t_in, bot_c + qz * t_in
    rel = S - qz
    side = (ez >= bot_e) & (ez <= top_e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.where((ez > top_e) & (rel < 0), (top_c - C[2]) / rel, np.inf)
        t_bot = np.where((ez < bot_e) & (rel > 0), (bot_c - C[2]) / rel, np.inf)
    th = np.where(side, t_in, np.minimum(t_top, t_bot))
    ok = (t_in < t_out) & (t_in > 0.05) & (th <= t_out)
    fc = np.where(side, ax.astype(np.int8), np.where(t_top <= t_bot, FACE_TOP, FACE_BOTTOM)).astype(np.int8)
    return np.where(ok, th, np.inf), fc


def render_view(world: World, boxes: Boxes, T_w_c: np.ndarray, K: np.ndarray, size: tuple[int, int],
                noise_seed: tuple[int, ...] | None = None, exposure: float = 1.0,
                moving_from: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render one view of ``world`` with the frame's ``boxes``: RGB uint8 (H, W, 3), depth float32 (H, W)
    in metres along z (0 = sky), and a bool (H, W) mask of the pixels that see a box with index
    >= ``moving_from`` (the independently moving ones; all False when None).

    ``noise_seed`` seeds the sensor noise (None: no noise); ``exposure`` scales the light.
    """
    W, H = size
    rays = camera_rays(T_w_c, K, size)
    t, box, face = cast(world, boxes, rays)
    depth = np.where(np.isfinite(t), t / rays.L, 0.0).astype(np.float32)
    img = shade(world, boxes, rays, t, box, face, float(K[0, 0]))
    img *= np.float32(255.0 * exposure)
    if noise_seed is not None:
        img += np.random.default_rng(list(noise_seed)).standard_normal(img.shape, np.float32) * np.float32(NOISE_SIGMA)
    moving = (box >= moving_from) if moving_from is not None else np.zeros((H, W), bool)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), depth, moving
