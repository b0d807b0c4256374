"""Shading of the cast pixels: textured albedo of every material under the drive's sun, and the sky.

Conventions: every texture is a function of the surface point (world
coordinates, or a box's own axes for cars, which move), so a point looks the
same from every frame. Light is Lambertian (``AMBIENT``, ``SKY_LIGHT``,
``SUN_LIGHT``), the sun's part shaded by the boxes (:mod:`savo.synth.shadow`).
A pixel's footprint on a surface is an ellipse (``minor`` = distance / fx
across the view, ``major`` = minor / cos(incidence) along it) by which
patterns and texture taps are filtered (docs/synth.md, "Appearance").
Shapes: images (H, W, 3) linear RGB float32, per-pixel values (n,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth import noise as nz
from savo.synth.rays import FACE_BOTTOM, FACE_TOP, GROUND, MAX_RANGE, Rays
from savo.synth.shadow import sun_visibility
from savo.synth.texture import MipTexture
from savo.synth.world import (BRICK, BUILDING, CANOPY, CAR, CONCRETE, CRATE, GLASS, HEDGE, PAVEMENT, PLASTER,
                              POLE, SIGN, TRUNK, Boxes, World)

F32 = np.float32
MOTTLE_ROAD = 1.5      # strength of the 0.25-2 m blotches on asphalt (worn, patched, damp)
MOTTLE_OTHER = 0.8     # ... on paving, grass and (x 0.7) walls
EXPOSURE = 0.9         # scene light to [0, 1] before the drive's auto-exposure gain
GLASS_LEVEL = 0.4      # window glass mirrors the sky: its mean albedo
# Lambertian light of a surface with unit normal n: (AMBIENT + SKY_LIGHT n_z + SUN_LIGHT max(n·sun, 0)) × EXPOSURE,
# the sun's part times its visibility (cast shadows, searched up to SHADOW_REACH m from the camera)
AMBIENT = np.float32(0.36)      # light from every direction
SKY_LIGHT = np.float32(0.14)    # more of the sky's light on faces that look up
SUN_LIGHT = np.float32(0.72)    # the sun's light on a face turned to it
SHADOW_REACH = MAX_RANGE + 60.0
X_AXIS, Y_AXIS, Z_AXIS = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


@dataclass
class Footprint:
    """Per-pixel footprint ellipse: lengths (m) and unit axes in the surface, as float32 components."""
    minor: np.ndarray
    major: np.ndarray
    m: tuple               # (mx, my, mz): major axis, along the view
    w: tuple               # (wx, wy, wz): minor axis, across it

    def along(self, e) -> np.ndarray:
        """Extent of the footprint along unit vectors e = (ex, ey, ez) (arrays or scalars)."""
        a = (self.w[0] * e[0] + self.w[1] * e[1] + self.w[2] * e[2]) * self.minor
        b = (self.m[0] * e[0] + self.m[1] * e[1] + self.m[2] * e[2]) * self.major
        return np.sqrt(a * a + b * b)

    def take(self, sel) -> "Footprint":
        return Footprint(self.minor[sel], self.major[sel], tuple(c[sel] for c in self.m),
                         tuple(c[sel] for c in self.w))


def tex(t: MipTexture, u: np.ndarray, v: np.ndarray, fp: Footprint, eu, ev, taps: int = 2) -> np.ndarray:
    """Tile ``t`` at (u, v) m on a surface whose u and v axes are eu, ev ((x, y, z) components):
    one tap, or two along the major axis where the footprint is elongated (``taps=1``: always one,
    at the mip level of half the major axis, for tiles of slow variations)."""
    if taps == 1:
        return t.sample(u, v, np.maximum(fp.minor, 0.5 * fp.major))
    two = fp.major > 2 * fp.minor
    out = np.empty(np.shape(u), F32)
    one = np.nonzero(~two)[0]
    if one.size:
        out[one] = t.sample(u[one], v[one], np.maximum(fp.minor[one], fp.major[one]))
    sel = np.nonzero(two)[0]
    if sel.size:
        f = fp.take(sel)
        du = 0.25 * f.major * (f.m[0] * _c(eu, 0, sel) + f.m[1] * _c(eu, 1, sel) + f.m[2] * _c(eu, 2, sel))
        dv = 0.25 * f.major * (f.m[0] * _c(ev, 0, sel) + f.m[1] * _c(ev, 1, sel) + f.m[2] * _c(ev, 2, sel))
        us, vs, level = u[sel], v[sel], 0.5 * f.major
        out[sel] = 0.5 * (t.sample(us - du, vs - dv, level) + t.sample(us + du, vs + dv, level))
    return out


def _c(e, i, sel):
    """Component i of an axis given as scalars or per-pixel arrays, restricted to ``sel``."""
    return e[i][sel] if np.ndim(e[i]) else e[i]


def _cells(a: np.ndarray, b: np.ndarray, size_a, size_b, fa, fb, seed: int) -> np.ndarray:
    """Random value in [-0.5, 0.5] per (size_a x size_b) cell, faded to 0 where cells are below the footprint."""
    h = nz._hash(np.floor(a / size_a), np.floor(b / size_b), seed) - 0.5
    return h * nz.fade(1.0 / size_a, fa) * nz.fade(1.0 / size_b, fb)


def _joints(x: np.ndarray, period, width: float, fp) -> np.ndarray:
    """Anti-aliased indicator of thin joints every ``period`` m (centred on multiples of it)."""
    return nz.periodic_band(x + width / 2, period, 0.0, width, fp)


def shade(world: World, boxes: Boxes, rays: Rays, t, box, face, fx: float) -> np.ndarray:
    """Linear RGB (H, W, 3) float32 of the view cast by :func:`savo.synth.render.cast`: ``t`` (H, W) horizontal
    distance of each pixel's hit (inf: sky), ``box`` and ``face`` its ids (:mod:`savo.synth.rays`), ``fx`` px."""
    H, W = t.shape
    img = np.empty((H * W, 3), F32)
    flat = np.isfinite(t).ravel()
    sel, bx, kind, n_ground = _hits_by_material(boxes, box, flat)
    C = rays.C
    tt = t.ravel()[sel]
    dx, dy, sl = rays.dx.ravel()[sel], rays.dy.ravel()[sel], rays.slope.ravel()[sel]
    P = np.stack([C[0] + tt * dx, C[1] + tt * dy, C[2] + tt * sl], 1)
    inv = (1.0 / np.sqrt(1 + sl * sl)).astype(F32)
    ray = (dx.astype(F32) * inv, dy.astype(F32) * inv, sl.astype(F32) * inv)
    fc = face.ravel()[sel]
    b = np.maximum(bx, 0)
    normal, cos = _normals(world, boxes, P, b, fc, n_ground, ray)
    minor = (tt / inv / fx).astype(F32)
    fp = _footprint(minor, cos, normal, ray)
    P32 = P.astype(F32)                   # surface coordinates for texturing (0.1 mm at 2 km)
    n = len(b)
    col = np.empty((n, 3), F32)
    if n_ground:
        g = slice(0, n_ground)
        col[g] = _ground(world, P32[g], fp.take(g), C)
    if n > n_ground:
        k = slice(n_ground, n)
        col[k] = _boxes(world, boxes, P32[k], b[k], fc[k], fp.take(k), kind[k])
    img[sel] = col * _light(world, boxes, P, bx, normal, minor, C)[:, None]
    sky = np.nonzero(~flat)[0]
    if sky.size:
        sd = rays.slope.ravel()[sky]
        iv = 1.0 / np.sqrt(1 + sd * sd)
        img[sky] = _sky(rays.dx.ravel()[sky] * iv, rays.dy.ravel()[sky] * iv, sd * iv, world.seed)
    return img.reshape(H, W, 3)


def _hits_by_material(boxes: Boxes, box: np.ndarray, flat: np.ndarray):
    """(sel, bx, kind, n_ground): the flat indices of the pixels that hit something, their box ids and
    materials (-1: ground), ordered ground first and then material by material (each kind one slice)."""
    sel = np.nonzero(flat)[0]
    bx = box.ravel()[sel]
    kind = np.where(bx == GROUND, -1, boxes.mat[np.maximum(bx, 0)] if len(boxes) else 0).astype(np.int16)
    order = np.argsort(kind, kind="stable")                     # a radix sort on int16
    sel, bx, kind = sel[order], bx[order], kind[order]
    return sel, bx, kind, int(np.count_nonzero(kind < 0))


def _normals(world: World, boxes: Boxes, P, b, fc, n_ground: int, ray):
    """Unit surface normals (nx, ny, nz) facing the camera (float32, n each) and |cos| of the incidence:
    the ground's from the terrain, side faces along a box axis, tops and bottoms tilted as the box."""
    rx, ry, rz = ray
    cs = boxes.cs[b].astype(F32) if len(boxes) else np.zeros((len(b), 2), F32)
    n = len(b)
    nx, ny, nz_ = np.zeros(n, F32), np.zeros(n, F32), np.ones(n, F32)
    if n_ground:
        _, gx, gy = world.terrain.height_grad(P[:n_ground, 0], P[:n_ground, 1])
        nx[:n_ground], ny[:n_ground] = -gx, -gy
    s0, s1 = fc == 0, fc == 1
    s0[:n_ground] = s1[:n_ground] = False
    nx[s0], ny[s0], nz_[s0] = cs[s0, 0], cs[s0, 1], 0.0
    nx[s1], ny[s1], nz_[s1] = -cs[s1, 1], cs[s1, 0], 0.0
    tb = (fc == FACE_TOP) | (fc == FACE_BOTTOM)
    tb[:n_ground] = False
    if tb.any():
        gg = boxes.g[b[tb]]
        c_ = cs[tb]
        nx[tb] = -(gg[:, 0] * c_[:, 0] - gg[:, 1] * c_[:, 1])
        ny[tb] = -(gg[:, 0] * c_[:, 1] + gg[:, 1] * c_[:, 0])
    norm = np.sqrt(nx * nx + ny * ny + nz_ * nz_)
    nr = (nx * rx + ny * ry + nz_ * rz) / norm
    flip = -np.sign(nr + F32(1e-12)) / norm                    # face the camera
    return (nx * flip, ny * flip, nz_ * flip), np.abs(nr)


def _footprint(minor, cos, normal, ray) -> Footprint:
    """The pixels' footprint ellipses: ``minor`` (m) across the view, minor / cos along the view ray's
    projection onto the surface (any axis in the surface when the view is head-on)."""
    nx, ny, nz_ = normal
    rx, ry, rz = ray
    major = minor / np.maximum(cos, F32(0.02))
    ndr = nx * rx + ny * ry + nz_ * rz                          # the view ray projected onto the surface
    mx, my, mz = rx - ndr * nx, ry - ndr * ny, rz - ndr * nz_
    ml = np.sqrt(mx * mx + my * my + mz * mz)
    head_on = ml < 1e-6                                         # looking straight at the surface
    ml = np.where(head_on, F32(1.0), ml)
    mx, my, mz = np.where(head_on, ny, mx / ml), np.where(head_on, -nx, my / ml), np.where(head_on, F32(0.0), mz / ml)
    return Footprint(minor, major, (mx, my, mz), (ny * mz - nz_ * my, nz_ * mx - nx * mz, nx * my - ny * mx))


def _light(world: World, boxes: Boxes, P, bx, normal, minor, C) -> np.ndarray:
    """The light (float32, n) on surface points P (n, 3) of boxes ``bx`` with unit ``normal``s: the module's
    Lambertian sum, the sun's part shaded by the boxes' cast shadows."""
    nx, ny, nz_ = normal
    sun = world.sun
    lit = np.clip(nx * sun[0] + ny * sun[1] + nz_ * sun[2], 0, None)
    facing = np.nonzero(lit > 0)[0]
    if facing.size:
        lit[facing] *= sun_visibility(boxes, P[facing], bx[facing], sun, minor[facing], C[:2], SHADOW_REACH)
    return (AMBIENT + SKY_LIGHT * nz_ + SUN_LIGHT * lit) * F32(EXPOSURE)


def _sky(rx, ry, rz, seed: int) -> np.ndarray:
    """Sky colour of unit world ray directions: a gradient with clouds (points at infinity)."""
    up = np.clip(rz, 0.0, 1.0)
    flat = np.maximum(up, 0.12)                    # cloud layer coordinates, stretched no more near the horizon
    px, py = rx / flat * 40.0, ry / flat * 40.0
    cloud = np.clip(nz.value_noise(px, py, 0.02, seed) * 0.7 + nz.value_noise(px, py, 0.06, seed + 1) * 0.3
                    - 0.45, 0, 1) * 1.6 * np.clip(up / 0.12, 0, 1)     # and fade into the haze there
    blue = np.stack([0.55 - 0.25 * up, 0.7 - 0.2 * up, 0.95 - 0.05 * up], 1).astype(F32)
    return np.clip(blue * (1 - cloud[:, None]) + 0.92 * cloud[:, None], 0, 1)


# --------------------------------------------------------------------------- the ground
def _ground(world: World, P, fp: Footprint, C) -> np.ndarray:
    """Asphalt with markings on the roads, grass and earth elsewhere."""
    tx = world.textures
    sec = world.roads.section
    x, y = P[:, 0], P[:, 1]
    s, d, h = world.roads.coords(x, y, C[:2], MAX_RANGE + 10.0)
    s, d = s.astype(F32), d.astype(F32)
    ch, sh = np.cos(h).astype(F32), np.sin(h).astype(F32)
    fs, fd = fp.along((ch, sh, 0.0)), fp.along((-sh, ch, 0.0))
    on_road = np.clip((sec.half - np.abs(d)) / np.maximum(fd, 1e-4) + 0.5, 0, 1).astype(F32)
    stain = tx.stain.smooth(x, y)
    out = np.zeros((len(x), 3), F32)
    r = np.nonzero(on_road > 0)[0]
    if r.size:
        out[r] = _asphalt(world, x[r], y[r], s[r], d[r], fp.take(r), fs[r], fd[r], stain[r])
    gr = np.nonzero(on_road < 1)[0]
    if gr.size:
        fg = fp.take(gr)
        blades = tex(tx.grass, x[gr], y[gr], fg, X_AXIS, Y_AXIS) * (
            1 + MOTTLE_OTHER * (tex(tx.mottle, y[gr] + 5.1, x[gr], fg, Y_AXIS, X_AXIS, 1) - 1))
        dry = stain[gr] - 1
        grass = np.stack([0.2 + 0.25 * dry, 0.33 + 0.1 * dry, 0.12 + 0.04 * dry], 1).astype(F32) * blades[:, None]
        w = on_road[gr, None]
        out[gr] = out[gr] * w + grass * (1 - w)
    return out


def _asphalt(world: World, x, y, s, d, fp: Footprint, fs, fd, stain) -> np.ndarray:
    """Road surface: aggregate grain with cracks, stains, repair patches, a gutter, and worn markings."""
    net = world.roads
    sec = net.section
    ad = np.abs(d)
    grain = tex(world.textures.asphalt, x, y, fp, X_AXIS, Y_AXIS)
    cell_s, cell_d = 7.0, sec.lane
    cs, cd = np.floor(s / cell_s), np.floor(d / cell_d)
    hs = nz._hash(cs, cd, world.seed + 17)
    h2 = nz._hash(cs, cd, world.seed + 18)
    patch = (hs < 0.18) * nz.band(s - cs * cell_s, 0.4 + 2.5 * h2, 6.6 - 2.0 * hs, fs) * \
        nz.band(d - cd * cell_d, 0.25, cell_d - 0.25, fd)
    tone = np.where(h2 < 0.5, 0.72, 1.25).astype(F32)
    grain = grain * (1 + MOTTLE_ROAD * (tex(world.textures.mottle, x, y, fp, X_AXIS, Y_AXIS, 1) - 1))
    lum = grain * stain * (1 + patch * (tone - 1)) * (1 - 0.2 * nz.band(ad, sec.half - 0.4, sec.half + 0.1, fd))
    asphalt = world.asphalt * lum
    # markings, suppressed in junctions; zebra crossings and stop lines on their approaches
    a1, a2 = net.junction_coords(x, y)
    hw = sec.half
    zone = ((np.abs(a2) < hw) & (np.abs(a1) < hw + 5.6)) | ((np.abs(a1) < hw) & (np.abs(a2) < hw + 5.6))
    lw = 0.06
    if sec.lanes == 1:
        lines = nz.band(d, -lw, lw, fd) * nz.periodic_band(s, 9.0, 0.0, 3.0, fs) + \
            nz.band(ad, sec.lane - lw, sec.lane + lw, fd)
    else:
        lines = nz.band(ad, 0.08, 0.2, fd) + nz.band(ad, sec.lane - lw, sec.lane + lw, fd) * \
            nz.periodic_band(s, 9.0, 0.0, 3.0, fs) + nz.band(ad, 2 * sec.lane - lw, 2 * sec.lane + lw, fd)
    mark = lines * ~zone
    near = np.nonzero(np.minimum(np.abs(a1), np.abs(a2)) < hw)[0]   # only there can a crossing or stop line be
    if near.size:
        b1, b2, f1, f2 = np.abs(a1[near]), np.abs(a2[near]), fs[near], fd[near]   # junction axes ~ road axes
        zebra = (nz.band(b1, hw + 1.0, hw + 4.0, f1) * nz.band(b2, 0.0, hw - 0.5, f2)
                 * nz.periodic_band(a2[near], 1.0, 0.0, 0.5, f2)
                 + nz.band(b2, hw + 1.0, hw + 4.0, f2) * nz.band(b1, 0.0, hw - 0.5, f1)
                 * nz.periodic_band(a1[near], 1.0, 0.0, 0.5, f1))
        stop = (nz.band(b1, hw + 4.8, hw + 5.3, f1) * (np.sign(a2[near]) == np.sign(a1[near]))
                * nz.band(b2, 0.0, sec.carriageway, f2)
                + nz.band(b2, hw + 4.8, hw + 5.3, f2) * (np.sign(a1[near]) == -np.sign(a2[near]))
                * nz.band(b1, 0.0, sec.carriageway, f1))
        mark[near] += zebra + stop
    mark = np.clip(mark, 0, 1) * np.clip(0.55 + 0.45 * grain, 0, 1.2)
    grey = asphalt * (1 - mark)
    white = 0.86 * mark
    return np.stack([grey + white, grey + white, grey * 1.04 + white * 0.95], 1).astype(F32)


# --------------------------------------------------------------------------- boxes
def _boxes(world: World, boxes: Boxes, P, b, fc, fp: Footprint, mat: np.ndarray) -> np.ndarray:
    """Albedo of box surface points P (n, 3) of boxes b seen on faces fc; ``mat`` (their boxes' material)
    is sorted, so each material is one slice."""
    tx = world.textures
    col = np.empty((len(b), 3), F32)
    side = fc < FACE_TOP
    c, s_ = boxes.cs[b, 0].astype(F32), boxes.cs[b, 1].astype(F32)
    rx, ry = P[:, 0] - boxes.c[b, 0].astype(F32), P[:, 1] - boxes.c[b, 1].astype(F32)
    l1, l2 = rx * c + ry * s_, -rx * s_ + ry * c
    wx, wy = P[:, 0] * c + P[:, 1] * s_, -P[:, 0] * s_ + P[:, 1] * c    # world-anchored, along the box axes
    zl = P[:, 2] - boxes.zref[b].astype(F32)
    # face axes: u horizontal along the face (tops: a1), v up (tops: a2)
    f0 = fc == 0
    zero = np.zeros(len(b), F32)
    eu = (np.where(f0, -s_, c), np.where(f0, c, s_), zero)
    ev = (np.where(side, zero, -s_), np.where(side, zero, c), np.where(side, F32(1.0), zero))
    base = boxes.color[b]
    starts = np.flatnonzero(np.diff(mat, prepend=mat[:1] - 1))
    for lo, hi in zip(starts, np.append(starts[1:], len(mat))):
        mid = mat[lo]
        k = slice(int(lo), int(hi))
        f = fp.take(k)
        euk, evk = tuple(e[k] for e in eu), tuple(e[k] for e in ev)
        fu, fv = f.along(euk), f.along(evk)
        sd, fk, bk = side[k], fc[k], b[k]
        if mid == PAVEMENT:
            u = np.where(fk == 0, wy[k], wx[k])
            v = np.where(sd, zl[k], wy[k])
            size = 0.3 + 0.1 * (world.seed % 3)
            gr = tex(tx.grain, u, v, f, euk, evk)
            stone = 1 + 0.35 * _cells(u, v, size, size, fu, fv, world.seed + 3)
            joints = 1 - 0.45 * np.maximum(_joints(u, size, 0.015, fu), _joints(v, size, 0.015, fv))
            kerb = (1.2 + 0.3 * _cells(u, 0 * v, 1.0, 1.0, fu, fv, world.seed + 4)) * (1 - 0.5 * _joints(u, 1.0, 0.01, fu))
            mot = 1 + MOTTLE_OTHER * (tex(tx.mottle, u + 3.7, v, f, euk, evk, 1) - 1)
            col[k] = base[k] * (gr * mot * np.where(sd, kerb, stone * joints))[:, None]
        elif mid == BUILDING:
            col[k] = _facade(world, boxes, bk, fk, l1[k], l2[k], zl[k], f, euk, evk, fu, fv, base[k])
        elif mid == CAR:
            col[k] = _car(boxes, bk, fk, l1[k], l2[k], zl[k], fu, fv, base[k], tx)
        elif mid in (CANOPY, HEDGE):
            u = np.where(sd, np.where(fk == 0, wy[k], wx[k]), wx[k])
            v = np.where(sd, P[k, 2], wy[k])
            scale = 1.0 if mid == CANOPY else 1.6
            leaves = tex(tx.foliage, u * scale, v * scale, f, euk, evk)
            col[k] = base[k] * (leaves * tx.stain.smooth(u * 16.0, v * 16.0))[:, None]
        elif mid == TRUNK:
            u = np.where(fk == 0, l2[k], l1[k]) + boxes.ident[bk] * 0.37
            col[k] = base[k] * tex(tx.bark, u, zl[k], f, euk, evk)[:, None]
        elif mid == POLE:
            col[k] = base[k] * (1 - 0.15 * nz.band(np.mod(zl[k], 1.0), 0.0, 0.03, fv))[:, None]
        elif mid == CRATE:
            u = np.where(fk == 0, l2[k], l1[k])
            planks = 1 - 0.4 * _joints(np.where(sd, zl[k], l2[k]), 0.2, 0.02, fv)
            col[k] = base[k] * (planks * tex(tx.grain, u, zl[k], f, euk, evk))[:, None]
        elif mid == SIGN:
            col[k] = _sign(boxes, bk, fk, l2[k], zl[k], fu, fv, base[k])
        else:
            col[k] = base[k]
    return col


def _facade(world, boxes, b, fc, l1, l2, zl, fp, eu, ev, fu, fv, base) -> np.ndarray:
    """Brick, plaster, concrete or glass walls with storeys of windows; gravel roofs."""
    tx = world.textures
    out = np.empty((len(b), 3), F32)
    roof = fc >= FACE_TOP
    ri = np.nonzero(roof)[0]
    if ri.size:
        gravel = 0.35 * tex(tx.grain, l1[ri], l2[ri], fp.take(ri), tuple(e[ri] for e in eu),
                            tuple(e[ri] for e in ev))
        out[ri] = gravel[:, None] * np.array([1.0, 0.98, 0.95], F32)
    k = np.nonzero(~roof)[0]
    if k.size == 0:
        return out
    b, fc, l1, l2, v, base = b[k], fc[k], l1[k], l2[k], zl[k], base[k]
    fp, fu, fv = fp.take(k), fu[k], fv[k]
    eu, ev = tuple(e[k] for e in eu), tuple(e[k] for e in ev)
    u = np.where(fc == 0, l2 + boxes.h[b, 1], l1 + boxes.h[b, 0])
    style = boxes.style[b]
    storey, win_w, period, sill = (boxes.params[b, i] for i in range(4))
    seed = boxes.ident[b]
    wall = np.empty(len(b), F32)
    m = style == BRICK
    if m.any():
        course, length = 0.075, 0.24
        shift = np.mod(np.floor(v[m] / course), 2) * 0.5 * length
        brick = 1 + 0.45 * _cells(u[m] + shift, v[m], length, course, fu[m], fv[m], 77)
        mortar = np.maximum(_joints(v[m], course, 0.012, fv[m]), _joints(u[m] + shift, length, 0.012, fu[m]))
        wall[m] = brick * (1 - mortar) + 1.45 * mortar
    m = style == PLASTER
    if m.any():
        pl = tex(tx.plaster, u[m], v[m], fp.take(m), tuple(e[m] for e in eu), tuple(e[m] for e in ev), 1)
        cornice = nz.periodic_band(v[m], storey[m], 0.0, 0.25, fv[m])
        wall[m] = pl * (1 + 0.25 * cornice) * (1 - 0.12 * _joints(v[m], storey[m], 0.04, fv[m]))
    m = style == CONCRETE
    if m.any():
        panel_w = 1.2 + (seed[m] % 3) * 0.6
        pan = 1 + 0.3 * _cells(u[m], v[m], panel_w, storey[m], fu[m], fv[m], 91)
        jt = np.maximum(_joints(u[m], panel_w, 0.03, fu[m]), _joints(v[m], storey[m], 0.03, fv[m]))
        wall[m] = pan * (1 - 0.5 * jt) * tx.stain.smooth(u[m] * 8.0 + seed[m] * 3.1, v[m] * 2.0)
    m = style == GLASS
    if m.any():
        pane_w = 1.5
        pane = 0.6 * _cells(u[m], v[m], pane_w, storey[m], fu[m], fv[m], 57) + \
            tx.stain.smooth(u[m] * 6.0, v[m] * 6.0 + seed[m])
        mull = np.maximum(_joints(u[m], pane_w, 0.1, fu[m]), _joints(v[m], storey[m], 0.2, fv[m]))
        wall[m] = pane * (1 - mull) + 2.2 * mull
    dirt = 1 + 0.7 * MOTTLE_OTHER * (tex(tx.mottle, u + seed * 1.3, v, fp, eu, ev, 1) - 1)
    colour = base * (wall * dirt * tex(tx.grain, u, v, fp, eu, ev))[:, None]
    # windows in storeys (not on glass walls)
    offset = np.mod(seed * 0.37, 1.0) * period
    wu = np.mod(u - offset, period)
    wv = np.mod(v, storey)
    win_h = np.minimum(storey - sill - 0.45, 1.7)
    top = boxes.z[b, 1] - boxes.zref[b] - 0.5
    win = (nz.band(wu, (period - win_w) / 2, (period + win_w) / 2, fu) * nz.band(wv, sill, sill + win_h, fv)
           * nz.band(v, 0.5, top, fv) * (style != GLASS))
    w = np.nonzero(win > 0)[0]
    if w.size:
        inner = (nz.band(wu[w], (period[w] - win_w[w]) / 2 + 0.07, (period[w] + win_w[w]) / 2 - 0.07, fu[w])
                 * nz.band(wv[w], sill[w] + 0.07, sill[w] + win_h[w] - 0.07, fv[w]))
        pane = GLASS_LEVEL + 0.3 * (nz._hash(np.floor((u[w] - offset[w]) / period[w]), np.floor(v[w] / storey[w]), 31)
                                    - 0.5) * GLASS_LEVEL
        pane = pane * (1 + 0.4 * nz.band(wu[w], period[w] / 2 - 0.03, period[w] / 2 + 0.03, fu[w]))
        glass = np.stack([pane, pane * 1.08, pane * 1.2], 1).astype(F32)
        wcol = glass * inner[:, None] + F32(0.75) * (1 - inner[:, None])
        colour[w] = colour[w] * (1 - win[w, None]) + wcol * win[w, None]
    out[k] = colour
    return out


def _car(boxes, b, fc, l1, l2, zl, fu, fv, base, tx) -> np.ndarray:
    """Paint with wheels, sills, door seams and lights on the body; windows on the cabin."""
    out = base * (0.9 + 0.1 * tx.stain.smooth(l1 * 20.0, zl * 20.0 + l2))[:, None]
    cabin = boxes.style[b] == 1
    side = fc < FACE_TOP
    along = (fc == 1) & side                     # the long sides
    ends = (fc == 0) & side
    u = np.where(along, l1, l2)
    body = ~cabin & side
    wheel = np.zeros(len(b), F32)
    for c in (-1.35, 1.35):
        wheel = np.maximum(wheel, nz.band(np.hypot(u - c, zl - 0.33), -1.0, 0.32, np.maximum(fu, fv)) * along)
    sill = nz.band(zl, 0.0, 0.35, fv) * body
    seam = np.maximum(_joints(u + 0.3, 10.0, 0.02, fu), _joints(u - 0.9, 10.0, 0.02, fu)) * along * body
    lamp = nz.band(np.abs(u), 0.45, 0.8, fu) * nz.band(zl, 0.62, 0.8, fv) * ends * body
    plate = nz.band(np.abs(u), 0.0, 0.26, fu) * nz.band(zl, 0.36, 0.48, fv) * ends * body
    lamp_col = np.where((l1 > 0)[:, None], np.array([0.95, 0.92, 0.8], F32), np.array([0.7, 0.05, 0.04], F32))
    out = out * (1 - sill[:, None] * 0.55) * (1 - seam[:, None] * 0.6)
    out = out * (1 - wheel[:, None]) + F32(0.05) * wheel[:, None]
    out = out * (1 - lamp[:, None]) + lamp_col * lamp[:, None]
    out = out * (1 - plate[:, None]) + F32(0.9) * plate[:, None]
    zc = zl - (boxes.z[b, 0] - boxes.zref[b])         # height above the cabin's floor
    pillar = np.where(along, nz.band(np.abs(u), 0.0, 0.08, fu) + nz.band(np.abs(u), 1.05, 2.0, fu),
                      nz.band(np.abs(u), 0.62, 2.0, fu))
    glassy = nz.band(zc, 0.06, 0.46, fv) * (1 - np.clip(pillar, 0, 1)) * (cabin & side)
    out = out * (1 - glassy[:, None]) + np.array([0.08, 0.1, 0.12], F32) * glassy[:, None]
    return out


def _sign(boxes, b, fc, l2, zl, fu, fv, base) -> np.ndarray:
    """Road signs: a coloured ring with a white face and a bar, grey back and edges."""
    cz = boxes.z[b, 1] - boxes.zref[b] - 0.375
    rr = np.hypot(l2, zl - cz)
    f = np.maximum(fu, fv)
    ring = nz.band(rr, 0.22, 0.3, f)
    core = nz.band(rr, -1.0, 0.22, f)
    bar = nz.band(np.abs(zl - cz), 0.0, 0.05, fv) * nz.band(np.abs(l2), 0.0, 0.15, fu) * core
    col = base * ring[:, None] + F32(0.92) * (core - bar)[:, None] + F32(0.1) * bar[:, None] \
        + F32(0.55) * np.clip(1 - ring - core, 0, 1)[:, None]
    return np.where((fc == 0)[:, None], col, np.array([0.55, 0.56, 0.57], F32))
