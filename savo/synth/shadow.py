"""Cast shadows: how much of the sun a surface point sees past the boxes of the frame.

Conventions: world frame of :mod:`savo.synth.world`; the sun is a direction
(``World.sun``, unit vector towards it), so all sun rays are parallel. A point
is shaded by every box its sun ray passes through (slab test against the
footprint, then the top and bottom planes); edges are soft over the penumbra
of the sun's 0.53° disc, never narrower than the pixel's footprint. The
terrain casts no shadow and a surface never shades itself. Shapes: points
(n, 3), visibility (n,) in [0, 1].
"""

from __future__ import annotations

import numpy as np

SUN_SIZE = np.radians(0.53)
BIN = 1.0
KEY_STRIDE = 1e6        # m: sorts (bin, start) pairs as one number (worlds span far less)


def sun_visibility(boxes, P: np.ndarray, own: np.ndarray, sun: np.ndarray, footprint: np.ndarray,
                   centre: np.ndarray, radius: float) -> np.ndarray:
    """Share (0..1, float32) of the sun that each point P (n, 3) sees; ``own`` is the box each point lies
    on (negative: the ground), ``footprint`` its pixel footprint (m). Only boxes within ``radius`` of
    ``centre`` (horizontally) are considered."""
    n = len(P)
    vis = np.ones(n, np.float32)
    horiz = np.hypot(sun[0], sun[1])
    if n == 0 or len(boxes) == 0 or sun[2] <= 0 or horiz < 1e-6:
        return vis
    ds = np.array([sun[0], sun[1]]) / horiz
    dw = np.array([-ds[1], ds[0]])
    rise = sun[2] / horiz                                  # dz per horizontal metre towards the sun
    a1 = boxes.cs
    a2 = np.stack([-a1[:, 1], a1[:, 0]], 1)
    near = np.nonzero(np.hypot(*(boxes.c - centre).T) - np.hypot(*boxes.h.T) < radius)[0]
    if near.size == 0:
        return vis
    c, h = boxes.c[near], boxes.h[near]
    corners = np.stack([c + sx * h[:, :1] * a1[near] + sy * h[:, 1:] * a2[near]
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1)
    cu, cw = corners @ ds, corners @ dw
    top = boxes.z[near, 1] + np.abs(boxes.g[near, 0]) * h[:, 0] + np.abs(boxes.g[near, 1]) * h[:, 1]
    u_lo, u_hi = cu.min(1), cu.max(1)
    w0, w1 = np.floor(cw.min(1) / BIN).astype(np.int64), np.floor(cw.max(1) / BIN).astype(np.int64)
    # (bin, box) table sorted by bin, then by where the box starts along the sun's direction: a point
    # then needs only the boxes of its bin that start between LONGEST m behind it and its reach ahead
    span = w1 - w0 + 1
    owner = np.repeat(np.arange(near.size), span)
    bins = np.repeat(w0, span) + (np.arange(owner.size) - np.repeat(np.cumsum(span) - span, span))
    key = bins * KEY_STRIDE + u_lo[owner]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    pu, pw = P[:, :2] @ ds, P[:, :2] @ dw
    pb = np.floor(pw / BIN).astype(np.int64)
    longest = float((u_hi - u_lo).max())
    ahead = (top.max() - P[:, 2]) / rise                      # beyond this no box reaches the sun ray
    first = np.searchsorted(key, pb * KEY_STRIDE + pu - longest, "left")
    count = np.maximum(np.searchsorted(key, pb * KEY_STRIDE + pu + np.maximum(ahead, 0), "right") - first, 0)
    pix = np.repeat(np.arange(n), count)
    k = owner[np.repeat(first, count) + (np.arange(pix.size) - np.repeat(np.cumsum(count) - count, count))]
    # ahead of the point towards the sun, and low enough for the sun ray to pass below the top
    reach = (top[k] - P[pix, 2]) / rise
    keep = (u_hi[k] >= pu[pix]) & (u_lo[k] <= pu[pix] + reach) & (reach > 0) & (near[k] != own[pix])
    pix, b = pix[keep], near[k[keep]]
    if pix.size == 0:
        return vis
    # exact test: 2-D slab, then the heights of the ray against the bottom and top planes
    A1x, A1y = boxes.cs[b, 0], boxes.cs[b, 1]
    ox, oy = P[pix, 0] - boxes.c[b, 0], P[pix, 1] - boxes.c[b, 1]
    o1, o2 = ox * A1x + oy * A1y, -ox * A1y + oy * A1x
    d1, d2 = ds[0] * A1x + ds[1] * A1y, -ds[0] * A1y + ds[1] * A1x
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = 1.0 / np.where(np.abs(d1) < 1e-12, 1e-12, d1)
        r2 = 1.0 / np.where(np.abs(d2) < 1e-12, 1e-12, d2)
        ta, tb = (-boxes.h[b, 0] - o1) * r1, (boxes.h[b, 0] - o1) * r1
        tc, td = (-boxes.h[b, 1] - o2) * r2, (boxes.h[b, 1] - o2) * r2
    t_in = np.maximum(np.maximum(np.minimum(ta, tb), np.minimum(tc, td)), 0.0)
    t_out = np.minimum(np.maximum(ta, tb), np.maximum(tc, td))
    g1, g2 = boxes.g[b, 0], boxes.g[b, 1]
    base = g1 * o1 + g2 * o2
    q = g1 * d1 + g2 * d2
    z_in = P[pix, 2] + rise * t_in
    z_out = P[pix, 2] + rise * t_out
    cos_e = horiz / np.sqrt(horiz * horiz + sun[2] * sun[2])
    below_top = (boxes.z[b, 1] + base + q * t_in - z_in) * cos_e       # margins perpendicular to the ray, m
    above_bottom = (z_out - boxes.z[b, 0] - base - q * t_out) * cos_e
    chord = 0.35 * (t_out - t_in)                                      # how far from the silhouette's sides
    margin = np.minimum(np.minimum(below_top, above_bottom), chord)
    width = np.maximum(SUN_SIZE * np.maximum(t_in, 0.0) / cos_e, footprint[pix])
    shade = np.clip(margin / np.maximum(width, 1e-4) + 0.5, 0.0, 1.0)
    hit = np.nonzero(shade > 0)[0]
    if hit.size:
        dark = np.zeros(n, np.float32)
        np.maximum.at(dark, pix[hit], shade[hit].astype(np.float32))
        vis = 1.0 - dark
    return vis
