"""Mip-mapped periodic texture tiles, generated per world from its seed (numpy, no state).

Conventions: a tile is a square, seamlessly periodic luminance pattern of
``size`` texels covering ``period`` metres, with mean close to 1 (it
multiplies a surface's base colour). ``sample(u, v, fp)`` reads it at surface
coordinates (u, v) in metres with pixel footprint ``fp`` metres, trilinearly
between mip levels (each level the 2x2 box average of the one above), so
detail finer than the footprint is averaged away as a camera pixel would and
frames do not alias. ``LOD_BIAS`` levels of extra blur keep the finest
surviving detail at about three pixels a period, which bilinear warping
reproduces to within the sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOD_BIAS = 0.5


@dataclass(frozen=True)
class MipTexture:
    """All mip levels of one tile, flattened: level l is ``size >> l`` squared texels from ``offsets[l]``."""
    data: np.ndarray          # float32, all levels concatenated
    offsets: np.ndarray       # int64 (L,)
    sizes: np.ndarray         # int64 (L,), powers of two
    period: float             # metres covered by the tile

    @staticmethod
    def from_tile(tile: np.ndarray, period: float) -> "MipTexture":
        n = tile.shape[0]
        if tile.shape != (n, n) or n & (n - 1):
            raise ValueError("a texture tile must be square with a power-of-two side")
        levels = [tile.astype(np.float32)]
        while levels[-1].shape[0] > 1:
            a = levels[-1]
            levels.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
        sizes = np.array([lv.shape[0] for lv in levels], np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes ** 2)[:-1]]).astype(np.int64)
        return MipTexture(np.concatenate([lv.ravel() for lv in levels]), offsets, sizes, float(period))

    def _bilinear(self, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
        n = self.sizes[level]
        scale = (n / self.period).astype(np.float32)
        x = u * scale - np.float32(0.5)
        y = v * scale - np.float32(0.5)
        ix = np.floor(x)
        iy = np.floor(y)
        fx = x - ix
        fy = y - iy
        m = n - 1
        ix = ix.astype(np.int64)
        iy = iy.astype(np.int64)
        x0, x1 = ix & m, (ix + 1) & m
        off = self.offsets[level]
        r0, r1 = off + (iy & m) * n, off + ((iy + 1) & m) * n
        d = self.data
        a, b = d[r0 + x0], d[r0 + x1]
        c, e = d[r1 + x0], d[r1 + x1]
        top = a + (b - a) * fx
        return top + (c + (e - c) * fx - top) * fy

    def smooth(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear value at the finest level (for tiles of slow variations, which need no filtering)."""
        n = int(self.sizes[0])
        x = (np.asarray(u, np.float32) * np.float32(n / self.period)) - np.float32(0.5)
        y = (np.asarray(v, np.float32) * np.float32(n / self.period)) - np.float32(0.5)
        ix, iy = np.floor(x), np.floor(y)
        fx, fy = x - ix, y - iy
        ix, iy = ix.astype(np.int64), iy.astype(np.int64)
        x0, x1 = ix & (n - 1), (ix + 1) & (n - 1)
        r0, r1 = (iy & (n - 1)) * n, ((iy + 1) & (n - 1)) * n
        d = self.data
        top = d[r0 + x0] + (d[r0 + x1] - d[r0 + x0]) * fx
        return top + (d[r1 + x0] + (d[r1 + x1] - d[r1 + x0]) * fx - top) * fy

    def sample(self, u: np.ndarray, v: np.ndarray, fp: np.ndarray, bias: float = LOD_BIAS) -> np.ndarray:
        """Trilinear value at (u, v) metres for footprint ``fp`` metres (1-D arrays of one length)."""
        texel = self.period / self.sizes[0]
        lod = np.log2(np.maximum(fp, 1e-6).astype(np.float32) * np.float32(1.0 / texel)) + np.float32(bias)
        lod = np.clip(lod, 0.0, len(self.sizes) - 1.0)
        l0 = np.minimum(lod.astype(np.int64), len(self.sizes) - 2)
        f = lod - l0
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        a = self._bilinear(u, v, l0)
        b = self._bilinear(u, v, l0 + 1)
        return a + (b - a) * f


# --------------------------------------------------------------------------- tile generators
def periodic_noise(rng: np.random.Generator, n: int, cells: int) -> np.ndarray:
    """n x n smooth value noise in [0, 1] with ``cells`` lattice cells across the (periodic) tile."""
    lattice = rng.random((cells, cells)).astype(np.float32)
    pos = (np.arange(n) + 0.5) * (cells / n)
    i0 = np.floor(pos).astype(np.int64)
    t = (pos - i0).astype(np.float32)
    t = t * t * (3 - 2 * t)
    i0 %= cells
    i1 = (i0 + 1) % cells
    rows = lattice[:, i0] * (1 - t) + lattice[:, i1] * t          # (cells, n): interpolated along x
    return rows[i0] * (1 - t)[:, None] + rows[i1] * t[:, None]      # (n, n)


def fbm_tile(rng: np.random.Generator, n: int, cells: int, octaves: int, gain: float = 0.55) -> np.ndarray:
    """Fractal sum of periodic noise around 0 (octave k has cells * 2**k cells), roughly in [-0.5, 0.5]."""
    out = np.zeros((n, n), np.float32)
    amp, total = 1.0, 0.0
    for k in range(octaves):
        c = cells << k
        if c > n // 2:
            break
        out += amp * (periodic_noise(rng, n, c) - 0.5)
        total += amp
        amp *= gain
    return out / max(total, 1e-6) * 1.6


def speckle_tile(rng: np.random.Generator, n: int, density: float, radius_px: float) -> np.ndarray:
    """n x n periodic field of soft round spots (random centres and signed weights), around 0.

    Impulses blurred by a Gaussian of ``radius_px`` texels through the FFT (a periodic convolution).
    """
    count = max(1, int(density * n * n))
    field = np.zeros((n, n), np.float64)
    np.add.at(field, (rng.integers(0, n, count), rng.integers(0, n, count)),
              rng.choice([-1.0, 1.0], count) * rng.uniform(0.4, 1.0, count))
    f = np.fft.fftfreq(n)
    gauss = np.exp(-2 * (np.pi * radius_px) ** 2 * (f[:, None] ** 2 + f[None] ** 2))
    out = np.real(np.fft.ifft2(np.fft.fft2(field) * gauss)) * (2 * np.pi * radius_px ** 2)
    return out.astype(np.float32)


def crack_tile(rng: np.random.Generator, n: int, cracks: int, width_px: float) -> np.ndarray:
    """n x n periodic field in [0, 1] of thin meandering dark lines (1 on a crack)."""
    import cv2

    big = np.zeros((3 * n, 3 * n), np.uint8)      # drawn on 3x3 copies so that the tile wraps
    for _ in range(cracks):
        p = rng.random(2) * n + n
        ang = rng.uniform(0, 2 * np.pi)
        pts = [p.copy()]
        for _ in range(int(rng.integers(6, 16))):
            ang += rng.normal(0, 0.5)
            p = p + np.array([np.cos(ang), np.sin(ang)]) * rng.uniform(0.02, 0.06) * n
            pts.append(p.copy())
        line = np.round(np.array(pts) * 16).astype(np.int32)
        thick = max(1, int(round(width_px)))
        for dx in (-n, 0, n):
            for dy in (-n, 0, n):
                cv2.polylines(big, [line + np.array([dx, dy]) * 16], False, 255, thick, cv2.LINE_AA, 4)
    tile = big[n:2 * n, n:2 * n].astype(np.float32) / 255.0
    for dx in (0, n, 2 * n):              # fold the copies back (lines crossing the border)
        for dy in (0, n, 2 * n):
            tile = np.maximum(tile, big[dy:dy + n, dx:dx + n].astype(np.float32) / 255.0)
    return tile


@dataclass(frozen=True)
class Textures:
    """The tiles of one world (luminance factors with mean about 1)."""
    asphalt: MipTexture       # aggregate grain, stains and cracks; 4 m
    grain: MipTexture         # fine mineral grain (concrete, plaster, kerb, paving); 1 m
    plaster: MipTexture       # mottled render with streaks; 4 m
    grass: MipTexture         # blades and clumps; 2 m
    foliage: MipTexture       # leaves and gaps; 2 m
    bark: MipTexture          # vertical fissures; 1 m
    stain: MipTexture         # slow variations around 1 (stains, dry grass, dirt); 64 m, read unfiltered
    mottle: MipTexture        # blotches of 0.25-2 m (worn and patched asphalt, weathered paving); 16 m


def make_textures(seed: int) -> Textures:
    """Build every tile of a world from ``seed`` (same seed, same tiles)."""
    rng = np.random.default_rng([seed, 11])
    n = 256
    stones = speckle_tile(rng, 512, 0.004, 1.3)
    cracks = crack_tile(rng, 512, 3, 1.2)
    asphalt = (1.0 + 0.55 * fbm_tile(rng, 512, 4, 7, 0.7) + 0.35 * np.tanh(stones)) * (1 - 0.6 * cracks)
    grain = 1.0 + 0.45 * fbm_tile(rng, n, 8, 6, 0.75) + 0.25 * np.tanh(speckle_tile(rng, n, 0.01, 0.9))
    mottle = fbm_tile(rng, n, 2, 6, 0.6)
    plaster = 1.0 + 0.35 * mottle + 0.25 * (periodic_noise(rng, n, 32)[:1].repeat(n, 0) - 0.5)
    blades = fbm_tile(rng, n, 16, 4, 0.8)
    grass = 1.0 + 0.5 * fbm_tile(rng, n, 2, 5, 0.6) + 0.7 * np.tanh(2.5 * blades)
    leaves = fbm_tile(rng, n, 8, 5, 0.7)
    foliage = 1.0 + 0.9 * np.tanh(3.0 * leaves) + 0.3 * fbm_tile(rng, n, 2, 3, 0.5)
    fissure = periodic_noise(rng, n, 24)[:1].repeat(n, 0) * 0.6 + periodic_noise(rng, n, 6) * 0.4
    bark = 1.0 + 0.9 * (np.abs(fissure - 0.5) * 2 - 0.5) + 0.3 * fbm_tile(rng, n, 8, 4, 0.6)
    stain = 1.0 + fbm_tile(rng, 256, 4, 5, 0.6)
    mottle = 1.0 + fbm_tile(rng, 256, 8, 4, 0.75)
    mk = MipTexture.from_tile
    return Textures(asphalt=mk(np.clip(asphalt, 0.2, 2.0), 4.0), grain=mk(np.clip(grain, 0.3, 2.0), 1.0),
                    plaster=mk(np.clip(plaster, 0.4, 1.8), 4.0), grass=mk(np.clip(grass, 0.1, 2.2), 2.0),
                    foliage=mk(np.clip(foliage, 0.05, 2.2), 2.0), bark=mk(np.clip(bark, 0.2, 2.0), 1.0),
                    stain=mk(stain, 64.0), mottle=mk(np.clip(mottle, 0.3, 1.7), 16.0))
