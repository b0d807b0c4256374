"""Optical-flow backends, found through the entry-point group ``savo.flow``.

A backend is a class with a ``name``, a ``params`` dict (JSON-ready, the
effective parameters) and ``__call__(prev, next) -> float32 H×W×2`` on uint8
H×W grayscale frames. Conventions: flow is (u, v) in pixels; ``flow[y, x]``
moves pixel (x, y) of ``prev`` to (x + u, y + v) in ``next``.

savo's own backends are registered in its pyproject like any plugin's:
``farneback`` (cv2.calcOpticalFlowFarneback) and ``coarse2fine``.
"""

from __future__ import annotations

import functools
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Dict

import numpy as np

from savo.errors import ConfigError

GROUP = "savo.flow"


class FarnebackFlow:
    """Dense flow of Farnebäck (2003) through ``cv2.calcOpticalFlowFarneback``.

    Parameters are OpenCV's: ``pyr_scale`` (pyramid ratio), ``levels``,
    ``winsize`` (averaging window, px), ``iterations`` per level, ``poly_n``
    and ``poly_sigma`` (polynomial expansion neighbourhood and its Gaussian σ, px).
    """

    name = "farneback"

    def __init__(self, pyr_scale: float = 0.5, levels: int = 3, winsize: int = 15, iterations: int = 3,
                 poly_n: int = 5, poly_sigma: float = 1.2) -> None:
        self.params: Dict[str, Any] = dict(pyr_scale=float(pyr_scale), levels=int(levels), winsize=int(winsize),
                                           iterations=int(iterations), poly_n=int(poly_n),
                                           poly_sigma=float(poly_sigma))

    def __call__(self, prev: np.ndarray, next: np.ndarray) -> np.ndarray:
        import cv2

        p = self.params
        flow = cv2.calcOpticalFlowFarneback(prev, next, None, p["pyr_scale"], p["levels"], p["winsize"],
                                            p["iterations"], p["poly_n"], p["poly_sigma"], 0)
        return flow.astype(np.float32, copy=False)


class Coarse2FineFlow:
    """Coarse-to-fine variational flow in the manner of Ce Liu's Coarse2Fine / Brox et al. (2004).

    An image pyramid with ratio ``ratio`` (down to ``min_width`` px wide) is
    solved from the coarsest level up; at each level the upsampled flow is
    refined by OpenCV's ``VariationalRefinement`` (present in OpenCV 4.x and
    5.x): an energy with brightness constancy (weight ``delta``), gradient
    constancy (weight ``gamma``) and smoothness (weight ``alpha``), each under
    a robust Charbonnier penalty, minimised by ``fixed_point_iterations``
    outer fixed-point steps of ``sor_iterations`` SOR sweeps. Images are
    smoothed with a Gaussian of σ ``sigma`` px before each downsampling.
    Defaults were picked on savo synth street scenes at 416×128 (mean
    end-point error 2.1 px against the exact flow, Farneback's 4.1 px).
    """

    name = "coarse2fine"

    def __init__(self, ratio: float = 0.75, min_width: int = 20, alpha: float = 10.0, gamma: float = 10.0,
                 delta: float = 5.0, fixed_point_iterations: int = 10, sor_iterations: int = 5,
                 sigma: float = 0.67) -> None:
        if not 0.3 <= ratio < 1.0:
            raise ConfigError(f"coarse2fine ratio {ratio} is outside [0.3, 1); use about 0.75.")
        self.params: Dict[str, Any] = dict(ratio=float(ratio), min_width=int(min_width), alpha=float(alpha),
                                           gamma=float(gamma), delta=float(delta),
                                           fixed_point_iterations=int(fixed_point_iterations),
                                           sor_iterations=int(sor_iterations), sigma=float(sigma))

    def _pyramid(self, image: np.ndarray) -> list:
        import cv2

        levels = [image]
        while True:
            h, w = levels[-1].shape
            nw, nh = int(round(w * self.params["ratio"])), int(round(h * self.params["ratio"]))
            if nw < self.params["min_width"] or nh < 4:
                return levels
            smooth = cv2.GaussianBlur(levels[-1], (0, 0), self.params["sigma"])
            levels.append(cv2.resize(smooth, (nw, nh), interpolation=cv2.INTER_LINEAR))

    def __call__(self, prev: np.ndarray, next: np.ndarray) -> np.ndarray:
        import cv2

        p = self.params
        solver = cv2.VariationalRefinement_create()
        solver.setAlpha(p["alpha"])
        solver.setGamma(p["gamma"])
        solver.setDelta(p["delta"])
        solver.setFixedPointIterations(p["fixed_point_iterations"])
        solver.setSorIterations(p["sor_iterations"])
        pyr0, pyr1 = self._pyramid(prev), self._pyramid(next)
        flow = np.zeros(pyr0[-1].shape + (2,), np.float32)
        for i0, i1 in zip(reversed(pyr0), reversed(pyr1)):
            h, w = i0.shape
            if flow.shape[:2] != (h, w):
                sx, sy = w / flow.shape[1], h / flow.shape[0]
                flow = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
                flow[..., 0] *= sx
                flow[..., 1] *= sy
            flow = solver.calc(i0, i1, np.ascontiguousarray(flow))
        return flow.astype(np.float32, copy=False)


def available_backends() -> Dict[str, EntryPoint]:
    """The installed flow backends: name -> entry point of the ``savo.flow`` group."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


@functools.lru_cache(maxsize=None)
def _backend_class(name: str):
    """The class registered as ``name``, looked up once a process (a prep worker loads it for every task);
    a name not found is looked up again next time (exceptions are not cached)."""
    known = available_backends()
    if name not in known:
        listed = ", ".join(sorted(known)) or "none"
        raise ConfigError(f"flow backend {name!r} is not installed; the known ones are {listed} "
                          "(see `savo prep --list-flows`).")
    return known[name].load()


def load_backend(name: str, **params: Any):
    """Instantiate the backend registered as ``name`` with ``params``.

    Raises ConfigError naming the known backends when ``name`` is not
    installed, and the accepted parameters when one is not.
    """
    cls = _backend_class(name)
    try:
        backend = cls(**params)
    except TypeError as exc:
        raise ConfigError(f"flow backend {name!r} does not take these parameters ({exc}); "
                          "check the --flow-param names.") from None
    return backend


def describe_backends() -> str:
    """One line per installed backend: name, entry point and default parameters."""
    lines = []
    for name, ep in sorted(available_backends().items()):
        try:
            params = ep.load()().params
        except Exception as exc:  # a broken plugin is listed, not fatal
            params = f"(cannot load: {exc})"
        lines.append(f"{name:12s} {ep.value}  {params}")
    return "\n".join(lines) if lines else "no flow backends installed (entry-point group savo.flow)"
