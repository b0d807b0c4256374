"""Gentle rolling terrain: the height of the ground, and where a ray meets it.

Conventions: world frame x east, y north, z up, metres. The ground height
is ``h(x, y) = sum_i a_i cos(k_i . (x, y) + phi_i)``; its gradient never
exceeds ``grade`` = sum_i a_i |k_i| (the steepest slope, at most 3 %), and
its curvature is below ``grade * max |k_i|``. Roads, pavements and
everything standing on the ground follow it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Terrain:
    """Sum of cosine waves (wave vectors ``k`` rad/m, amplitudes ``amp`` m, phases ``phase``)."""
    k: np.ndarray
    amp: np.ndarray
    phase: np.ndarray

    @property
    def grade(self) -> float:
        """Upper bound of |grad h| (dimensionless)."""
        return float(np.sum(self.amp * np.linalg.norm(self.k, axis=1)))

    @property
    def curvature(self) -> float:
        """Upper bound of the second directional derivative of h (1/m)."""
        return float(np.sum(self.amp * np.linalg.norm(self.k, axis=1) ** 2))

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        arg = np.multiply.outer(np.asarray(x, np.float64), self.k[:, 0]) + \
            np.multiply.outer(np.asarray(y, np.float64), self.k[:, 1]) + self.phase
        return np.cos(arg) @ self.amp

    def height_grad(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, dh/dx, dh/dy) at the points."""
        arg = np.multiply.outer(np.asarray(x, np.float64), self.k[:, 0]) + \
            np.multiply.outer(np.asarray(y, np.float64), self.k[:, 1]) + self.phase
        s = np.sin(arg) * self.amp
        return np.cos(arg) @ self.amp, -(s @ self.k[:, 0]), -(s @ self.k[:, 1])


def make_terrain(rng: np.random.Generator, grade: float) -> Terrain:
    """Two waves of 250-700 m wavelength in random directions whose slopes add up to ``grade``."""
    n = 2
    lam = rng.uniform(250.0, 700.0, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    k = np.stack([np.cos(ang), np.sin(ang)], 1) * (2 * np.pi / lam)[:, None]
    w = rng.dirichlet(np.ones(n))
    amp = grade * w / np.linalg.norm(k, axis=1)
    return Terrain(k=k, amp=amp, phase=rng.uniform(0, 2 * np.pi, n))


def ground_hit(terrain: Terrain, C: np.ndarray, dx: np.ndarray, dy: np.ndarray, slope: np.ndarray,
               t_max: float) -> np.ndarray:
    """Horizontal distance t at which the rays C + t (dx, dy, slope) first meet the ground (inf: not by t_max).

    (dx, dy) are unit horizontal directions and ``slope`` dz per horizontal metre (1-D arrays). Along a
    ray every wave's phase is linear in t, so f(t) = C_z + slope t - h(C + t d) costs one cosine a wave.
    As |dh/dt| <= grade, the first root is at least (C_z - h(C)) / (grade - slope) away. Rays steeper
    than the grade (f strictly decreasing) are bracketed at once; shallower ones march in steps short
    enough that the curvature cannot hide a crossing deeper than 5 mm. Each bracket is then
    closed by Newton's method, falling back to bisection whenever a step would leave it, to 1e-7 m.
    """
    G = terrain.grade + 1e-9
    H0 = C[2] - float(terrain.height(C[0], C[1]))
    t = np.full(slope.size, np.inf)
    if H0 <= 0:
        return t
    lo = np.where(slope < G, H0 / np.maximum(G - slope, 1e-12), np.inf)
    steep = slope < -G
    hi = np.where(steep, np.minimum(H0 / np.maximum(-slope - G, 1e-12), t_max), t_max)
    idx = np.nonzero(lo < t_max)[0]
    if idx.size == 0:
        return t
    a, b, s = lo[idx], hi[idx], slope[idx]
    ray = _RayPhases(C[2], s, terrain.k @ C[:2] + terrain.phase,                  # phase at the camera
                     [dx[idx] * kx + dy[idx] * ky for kx, ky in terrain.k], terrain.amp)  # phase per metre
    hit = np.ones(idx.size, bool)                 # steep rays whose bracket ends before t_max surely hit
    open_end = np.nonzero(steep[idx] & (b >= t_max))[0]
    hit[open_end] = ray.gap(b[open_end], open_end) <= 0                 # f is monotone there
    shallow = np.nonzero(~steep[idx])[0]
    if shallow.size:
        step = max(np.sqrt(8 * 0.005 / max(terrain.curvature, 1e-12)), 0.25)   # sagitta 5 mm
        hit[shallow] = _march(ray, a, b, shallow, step, t_max)
    out = _newton(ray, a, b, np.nonzero(hit)[0], _second_order_guess(ray, H0, a, b))
    t[idx[hit]] = out[hit]
    return t


class _RayPhases:
    """The rays' height above the ground, f(t) = z + s t − Σ_m amp_m cos(alpha_m + beta_m t) (t horizontal m)."""

    def __init__(self, z: float, s: np.ndarray, alpha: np.ndarray, beta: list, amp: np.ndarray):
        self.z, self.s, self.alpha, self.beta, self.amp = z, s, alpha, beta, amp

    def gap(self, tt: np.ndarray, sel) -> np.ndarray:
        """f at distances ``tt`` of the rays ``sel`` (broadcast together)."""
        out = self.z + self.s[sel] * tt
        for m in range(len(self.amp)):
            out = out - self.amp[m] * np.cos(self.alpha[m] + self.beta[m][sel] * tt)
        return out


def _march(ray: _RayPhases, a: np.ndarray, b: np.ndarray, shallow: np.ndarray, step: float,
           t_max: float) -> np.ndarray:
    """March the ``shallow`` rays from ``a`` in ``step`` m to ``t_max``; narrow their brackets [a, b] (in place)
    to the first step that crosses the ground and return which of them do."""
    j = np.arange(int(np.ceil((t_max - a[shallow].min()) / step)) + 1)
    grid = np.minimum(a[shallow, None] + j[None] * step, t_max)
    below = ray.gap(grid, shallow[:, None]) <= 0
    first = below.argmax(1)
    hit = below.any(1)
    rows = np.arange(shallow.size)
    a[shallow] = np.where(hit, grid[rows, np.maximum(first - 1, 0)], a[shallow])
    b[shallow] = np.where(hit, grid[rows, first], b[shallow])
    return hit


def _second_order_guess(ray: _RayPhases, H0: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The root of f's second-order expansion about the camera, where it lies inside [a, b] (else the middle)."""
    slope1 = np.zeros(a.size)
    curv = np.zeros(a.size)
    for m in range(len(ray.amp)):
        slope1 += -ray.amp[m] * np.sin(ray.alpha[m]) * ray.beta[m]           # dh/dt at t = 0
        curv += -ray.amp[m] * np.cos(ray.alpha[m]) * ray.beta[m] ** 2        # d2h/dt2 at t = 0
    lin = ray.s - slope1                                          # f(t) ~ H0 + lin t - curv t^2 / 2
    disc = lin * lin + 2 * curv * H0
    with np.errstate(invalid="ignore", divide="ignore"):
        quad = np.where(np.abs(curv) > 1e-12, (lin + np.sqrt(np.maximum(disc, 0))) / np.where(
            np.abs(curv) > 1e-12, curv, 1.0), -H0 / np.minimum(lin, -1e-12))
    guess = np.where((disc >= 0) & (quad > 0), quad, -H0 / np.minimum(lin, -1e-12))
    return np.where((guess > a) & (guess < b), guess, 0.5 * (a + b))


def _newton(ray: _RayPhases, a: np.ndarray, b: np.ndarray, live: np.ndarray, tt: np.ndarray) -> np.ndarray:
    """Newton's method from ``tt`` on the ``live`` rays, kept inside their brackets [a, b] (bisection when a
    step would leave one; the brackets shrink in place), to 1e-7 m; the roots, ``tt`` elsewhere."""
    out = tt.copy()
    s, alpha, beta, amp = ray.s, ray.alpha, ray.beta, ray.amp
    for _ in range(60):
        if live.size == 0:
            break
        tl = tt[live]
        fv = ray.z + s[live] * tl
        dv = s[live].copy()
        for m in range(len(amp)):
            arg = alpha[m] + beta[m][live] * tl
            fv -= amp[m] * np.cos(arg)
            dv += amp[m] * beta[m][live] * np.sin(arg)
        al = np.where(fv > 0, tl, a[live])
        bl = np.where(fv > 0, b[live], tl)
        a[live], b[live] = al, bl
        nt = tl - fv / np.where(np.abs(dv) < 1e-12, -1e-12, dv)
        nt = np.where((nt >= al) & (nt <= bl), nt, 0.5 * (al + bl))
        tt[live] = nt
        out[live] = nt
        # a Newton step under 0.1 mm leaves an error of |f''/2f'| step^2 < 1e-9 m: done (bisection steps go on)
        live = live[(np.abs(nt - tl) >= (1e-4 if _ < 8 else 1e-7)) & (np.abs(fv) > 1e-10)]
    return out
