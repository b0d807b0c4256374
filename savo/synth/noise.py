"""Seeded procedural noise and anti-aliased patterns (numpy, no state).

Conventions: every function is a pure function of world coordinates (metres)
and a seed, so the same surface point gets the same value in every frame.
``fp`` arguments are the pixel footprint in metres: detail finer than the
footprint is faded to its mean (a mip-map-like box filter) so that frames do
not alias and photometric comparisons between frames stay meaningful.
"""

from __future__ import annotations

import numpy as np


def _hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Integer lattice hash -> float32 in [0, 1)."""
    salt = (int(seed) * 83492791 + 0x9E3779B9) & 0xFFFFFFFF
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ salt
    h = (h & 0xFFFFFFFF).astype(np.uint32)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def value_noise(x: np.ndarray, y: np.ndarray, freq: float, seed: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) with lattice spacing 1/freq metres."""
    fx = np.asarray(x, np.float64) * freq
    fy = np.asarray(y, np.float64) * freq
    ix = np.floor(fx)
    iy = np.floor(fy)
    tx = (fx - ix).astype(np.float32)
    ty = (fy - iy).astype(np.float32)
    tx = tx * tx * (3 - 2 * tx)
    ty = ty * ty * (3 - 2 * ty)
    ix = ix.astype(np.int64)
    iy = iy.astype(np.int64)
    a = _hash(ix, iy, seed)
    b = _hash(ix + 1, iy, seed)
    c = _hash(ix, iy + 1, seed)
    d = _hash(ix + 1, iy + 1, seed)
    return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty


def fade(freq: float, fp: np.ndarray) -> np.ndarray:
    """Weight of a detail of spatial frequency ``freq`` (1/m) seen with footprint ``fp`` (m)."""
    return np.clip(2.0 - 4.0 * freq * fp, 0.0, 1.0).astype(np.float32)


def fbm(x: np.ndarray, y: np.ndarray, fp: np.ndarray, seed: int, base_freq: float,
        octaves: int = 4) -> np.ndarray:
    """Band-limited fractal noise around 0 (roughly in [-0.5, 0.5])."""
    out = np.zeros(np.shape(x), np.float32)
    amp = 0.5
    freq = base_freq
    for o in range(octaves):
        w = fade(freq, fp)
        on = np.flatnonzero(w)                        # only where this octave is resolved
        if on.size == w.size:
            out += amp * w * (value_noise(x, y, freq, seed * 131 + o) - 0.5)
        elif on.size:
            out.flat[on] += amp * w.flat[on] * (value_noise(np.ravel(x)[on], np.ravel(y)[on], freq,
                                                            seed * 131 + o) - 0.5)
        amp *= 0.55
        freq *= 2.3
    return out


def band(x: np.ndarray, lo: float, hi: float, fp: np.ndarray) -> np.ndarray:
    """Anti-aliased indicator of ``lo <= x <= hi`` (box-filtered over ``fp``)."""
    w = np.maximum(1.5 * fp, 1e-3)
    return (np.clip((x - lo) / w + 0.5, 0, 1) * np.clip((hi - x) / w + 0.5, 0, 1)).astype(np.float32)


def periodic_band(x: np.ndarray, period: float, lo: float, hi: float, fp: np.ndarray) -> np.ndarray:
    """Anti-aliased indicator of ``lo <= x mod period <= hi``, faded to its duty cycle when unresolved."""
    r = np.mod(x, period)
    inside = np.maximum(band(r, lo, hi, fp), band(r - period, lo, hi, fp))
    duty = (hi - lo) / period
    keep = fade(1.0 / max(hi - lo, 1e-3), fp)
    return (inside * keep + duty * (1 - keep)).astype(np.float32)
