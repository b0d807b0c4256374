"""Depth metrics (Eigen protocol), crops, split files, and velodyne ground truth.

Conventions: depth in metres along the camera z axis; 0 in a ground-truth map
means "no LiDAR return". Split entries name a raw drive folder relative to the
data root (``2011_09_26/2011_09_26_drive_0002_sync``), a frame number and a
camera folder (``image_02`` left, ``image_03`` right).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from savo.errors import DataError, file_error

DEPTH_KEYS = ("abs_diff", "abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
# Crop fractions (rows top/bottom, columns left/right) of Garg et al. 2016 and Eigen et al. 2014.
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)
EIGEN_CROP = (0.3324324, 0.91351351, 0.0359477, 0.96405229)
SIDES = {"l": "image_02", "r": "image_03"}


def depth_errors(gt: np.ndarray, pred: np.ndarray) -> Dict[str, float]:
    """Errors between matching 1-D arrays of valid depths (already masked, cropped, scaled).

    Protocol: SfMLearner's / monodepth2's ``compute_errors`` (abs_rel, sq_rel,
    rmse, rmse_log, a1..a3 = share of pixels with max(gt/pred, pred/gt) below
    1.25, 1.25², 1.25³) plus ``abs_diff`` = mean |gt − pred| (metres), the seed
    report's Abs Diff column.
    """
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.ndim != 1 or gt.shape != pred.shape or gt.size == 0:
        raise DataError(f"Depth arrays have shapes {gt.shape} and {pred.shape}; pass two non-empty 1-D arrays "
                        "of the same valid pixels.")
    if np.any(gt <= 0) or np.any(pred <= 0):
        raise DataError("Depth arrays hold zero or negative depths; mask invalid pixels and clip predictions "
                        "to the depth cap first.")
    ratio = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_diff": float(np.mean(np.abs(diff))),
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff ** 2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(ratio < 1.25)),
        "a2": float(np.mean(ratio < 1.25 ** 2)),
        "a3": float(np.mean(ratio < 1.25 ** 3)),
    }


def crop_mask(shape: Sequence[int], crop: str = "garg") -> np.ndarray:
    """Boolean H×W mask of the ``garg`` or ``eigen`` crop (``none``: all True).

    Row/column bounds are the published fractions of the ground-truth size,
    truncated to integers as monodepth2 does.
    """
    h, w = int(shape[0]), int(shape[1])
    mask = np.zeros((h, w), dtype=bool)
    if crop == "none":
        mask[:] = True
        return mask
    fractions = {"garg": GARG_CROP, "eigen": EIGEN_CROP}.get(crop)
    if fractions is None:
        raise DataError(f"Unknown depth crop {crop!r}; use garg, eigen or none.")
    top, bottom = int(fractions[0] * h), int(fractions[1] * h)
    left, right = int(fractions[2] * w), int(fractions[3] * w)
    mask[top:bottom, left:right] = True
    return mask


def eigen_crop_mask(shape: Sequence[int]) -> np.ndarray:
    """The Eigen et al. crop of :func:`crop_mask`."""
    return crop_mask(shape, "eigen")


def _scored_pixels(gts: Sequence[np.ndarray], preds: Sequence[np.ndarray], crop: str, min_depth: float,
                   max_depth: float, median_scaling: bool, empty: str = "raise", clip: bool = True):
    """Yield (gt, pred, ratio) of each image's scored pixels, as :func:`evaluate_depth_maps` defines them.

    ``pred`` is resized to the ground truth's size, with ``median_scaling``
    multiplied by ``ratio`` = median(gt)/median(pred) (``ratio`` is None without
    scaling) and, with ``clip``, clipped to [min_depth, max_depth]. An image with no
    scored pixel raises DataError (``empty="raise"``) or yields empty arrays (``"keep"``).
    """
    import cv2

    if len(gts) != len(preds) or len(gts) == 0:
        raise DataError(f"Got {len(gts)} ground-truth and {len(preds)} predicted depth maps; pass one prediction "
                        "per ground-truth map.")
    for i, (gt, pred) in enumerate(zip(gts, preds)):
        gt = np.asarray(gt, dtype=np.float64)
        pred = np.asarray(pred, dtype=np.float64)
        if gt.ndim != 2 or pred.ndim != 2:
            raise DataError(f"Depth map {i} has shapes {gt.shape} (gt) and {pred.shape} (pred); pass H×W maps.")
        if pred.shape != gt.shape:
            pred = cv2.resize(pred, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
        mask = (gt > min_depth) & (gt < max_depth) & crop_mask(gt.shape, crop)
        if not mask.any():
            if empty == "raise":
                raise DataError(f"Ground-truth depth map {i} has no valid pixel inside the {crop} crop and "
                                f"{min_depth:g}..{max_depth:g} m; check the velodyne file of that frame.")
            yield gt[mask], pred[mask], None
            continue
        g, p = gt[mask], pred[mask]
        ratio = None
        if median_scaling:
            ratio = float(np.median(g) / max(np.median(p), 1e-12))
            p = p * ratio
        yield g, np.clip(p, min_depth, max_depth) if clip else p, ratio


def evaluate_depth_maps(gts: Sequence[np.ndarray], preds: Sequence[np.ndarray], crop: str = "garg",
                        min_depth: float = 1e-3, max_depth: float = 80.0,
                        median_scaling: bool = True) -> Dict[str, float]:
    """Eigen-protocol depth errors averaged over images, plus the spread of the scale ratios.

    For each image: the predicted depth map is resized (bilinear) to the ground
    truth's size; pixels with ``min_depth < gt < max_depth`` inside the crop are
    kept; with ``median_scaling`` the prediction is multiplied by
    median(gt)/median(pred) of those pixels; it is clipped to
    [min_depth, max_depth]; :func:`depth_errors` is computed. Returned: the mean of
    each error over images, ``images``, and ``scale_median`` / ``scale_std``
    (median of the ratios, std of ratios / median, as monodepth2 prints).
    Resizes depth, as SfMLearner's evaluation does (monodepth2 resizes disparity).
    """
    rows, ratios = [], []
    for g, p, ratio in _scored_pixels(gts, preds, crop, min_depth, max_depth, median_scaling):
        if ratio is not None:
            ratios.append(ratio)
        rows.append(depth_errors(g, p))
    result = {k: float(np.mean([r[k] for r in rows])) for k in DEPTH_KEYS}
    result["images"] = len(rows)
    if ratios:
        med = float(np.median(ratios))
        result["scale_median"] = med
        result["scale_std"] = float(np.std(np.asarray(ratios) / med))
    return result


DEPTH_BANDS = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0)


def abs_rel_by_depth(gts: Sequence[np.ndarray], preds: Sequence[np.ndarray], edges: Optional[Sequence[float]] = None,
                     crop: str = "garg", min_depth: float = 1e-3, max_depth: float = 80.0,
                     median_scaling: bool = True) -> List[Dict[str, float]]:
    """Where the Abs Rel of :func:`evaluate_depth_maps` comes from, by band of true depth (metres).

    Pixels are scored exactly as there (resized, cropped, median-scaled per
    image, clipped), and each pixel weighs 1 / (scored pixels of its image) /
    (images), the weight it has in the mean Abs Rel. One dict per band
    ``[lo, hi)`` of ``edges``: ``lo``, ``hi``, ``pixels`` (its share of that
    weight), ``abs_rel_part`` (its part of the mean Abs Rel: the parts of bands
    covering (min_depth, max_depth) sum to it), ``share`` (that part over the
    mean Abs Rel) and ``abs_rel`` (the weighted mean within the band; NaN when
    the band is empty). ``edges`` default to DEPTH_BANDS cut at ``max_depth``.
    """
    if edges is None:
        edges = [e for e in DEPTH_BANDS if e < max_depth] + [max_depth]
    edges = [float(e) for e in edges]
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise DataError(f"Depth band edges {edges} must be at least two increasing values in metres.")
    weight = np.zeros(len(edges) - 1)
    part = np.zeros(len(edges) - 1)
    n = 0
    for g, p, _ in _scored_pixels(gts, preds, crop, min_depth, max_depth, median_scaling):
        band = np.digitize(g, edges) - 1
        inside = (band >= 0) & (band < len(weight))
        rel = np.abs(g - p) / g
        weight += np.bincount(band[inside], minlength=len(weight)) / g.size
        part += np.bincount(band[inside], weights=rel[inside], minlength=len(weight)) / g.size
        n += 1
    weight, part = weight / n, part / n
    total = part.sum()
    return [{"lo": lo, "hi": hi, "pixels": float(w), "abs_rel_part": float(a),
             "share": float(a / total) if total > 0 else float("nan"),
             "abs_rel": float(a / w) if w > 0 else float("nan")}
            for lo, hi, w, a in zip(edges, edges[1:], weight, part)]


@dataclass(frozen=True)
class SplitEntry:
    """One test frame: raw drive folder (relative to the data root), frame number, camera folder, split line."""

    folder: str
    frame: int
    camera: str
    line: int

    def image_path(self, data_root: Path) -> Path:
        """The frame's image path under ``data_root`` (PNG, or JPEG where only that exists)."""
        base = Path(data_root) / self.folder / self.camera / "data" / f"{self.frame:010d}"
        png = base.with_suffix(".png")
        return png if png.exists() or not base.with_suffix(".jpg").exists() else base.with_suffix(".jpg")

    def velodyne_path(self, data_root: Path) -> Path:
        """The frame's LiDAR scan under ``data_root``."""
        return Path(data_root) / self.folder / "velodyne_points" / "data" / f"{self.frame:010d}.bin"


def _parse_path_entry(token: str, path: Path, line: int) -> SplitEntry:
    parts = Path(token).parts
    if len(parts) < 5 or parts[-2] != "data" or not Path(parts[-1]).stem.isdigit():
        raise file_error(path, f"{token!r} is not a raw image path", line=line,
                         fix="write <date>/<drive>_sync/image_0X/data/NNNNNNNNNN.png or '<folder> <frame> l|r'")
    return SplitEntry("/".join(parts[:-3]), int(Path(parts[-1]).stem), parts[-3], line)


def parse_split_file(path: "Path | str") -> List[SplitEntry]:
    """Read a depth split file in either common format.

    Accepted lines: one image path (SfMLearner's ``test_files_eigen.txt``, e.g.
    ``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``; extra
    tokens after it, like a right-image path, are ignored), or monodepth2's
    ``folder frame side`` with side ``l`` (image_02) or ``r`` (image_03). Blank
    lines are skipped.
    """
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "split file not found", fix="give a file listing the test frames")
    entries = []
    for n, raw in enumerate(path.read_text().splitlines(), start=1):
        tokens = raw.split()
        if not tokens:
            continue
        if len(tokens) == 3 and tokens[2] in SIDES and tokens[1].lstrip("-").isdigit():
            if int(tokens[1]) < 0:
                raise file_error(path, f"frame {tokens[1]} is negative", line=n, fix="use frame numbers ≥ 0")
            entries.append(SplitEntry(tokens[0].strip("/"), int(tokens[1]), SIDES[tokens[2]], n))
        elif len(tokens) == 3 and tokens[1].isdigit():
            raise file_error(path, f"side {tokens[2]!r} is neither l nor r", line=n, fix="write l or r")
        else:
            entries.append(_parse_path_entry(tokens[0], path, n))
    if not entries:
        raise file_error(path, "lists no frames", fix="write one test frame per line")
    return entries


def check_split_frames(data_root: "Path | str", entries: Sequence[SplitEntry], split_path: "Path | str") -> None:
    """Raise one DataError naming the split file line of the first frame whose image or scan is missing."""
    missing = [(e, p) for e in entries for p in (e.image_path(Path(data_root)), e.velodyne_path(Path(data_root)))
               if not p.is_file()]
    if missing:
        e, p = missing[0]
        more = f" (and {len(missing) - 1} more missing files)" if len(missing) > 1 else ""
        raise file_error(split_path, f"frame {e.frame} of {e.folder} needs {p}, which does not exist{more}",
                         line=e.line, fix=f"check --data-root {data_root} or remove the line")


def depth_ground_truth(data_root: "Path | str", entry: SplitEntry) -> np.ndarray:
    """H×W ground-truth depth (metres, 0 = none) of a split entry, from its velodyne scan.

    Projects with :func:`savo.kitti.velodyne_depth` into the entry's rectified
    camera at the image's size, with ``matlab_offset=True`` (the published
    Eigen-split ground truth).
    """
    from savo.kitti import read_velodyne, velodyne_depth
    from savo.kitti.images import png_size

    root = Path(data_root)
    image = entry.image_path(root)
    width, height = png_size(image)
    date_dir = root / entry.folder.split("/")[0]
    return velodyne_depth(read_velodyne(entry.velodyne_path(root)), date_dir, cam=int(entry.camera[-1]),
                          shape=(height, width), matlab_offset=True)



def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n−1 with ties given their mean rank."""
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = np.arange(len(x), dtype=np.float64)
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return sums[inverse] / counts[inverse]


def rank_correlation(gt: np.ndarray, pred: np.ndarray) -> float:
    """Spearman's ρ of two 1-D arrays of matching valid pixels (0 when either is constant).

    Scale-free and invariant to any monotone map of the prediction: +1 when the
    predicted depth orders pixels as the truth does, 0 for a constant map,
    negative when near things are predicted far.
    """
    gt, pred = np.asarray(gt, dtype=np.float64).ravel(), np.asarray(pred, dtype=np.float64).ravel()
    if gt.shape != pred.shape or gt.size < 2:
        raise DataError(f"rank_correlation needs two matching 1-D arrays of at least 2 values, got {gt.shape} "
                        f"and {pred.shape}; pass the valid pixels of one image.")
    a, b = _ranks(gt), _ranks(pred)
    a -= a.mean()
    b -= b.mean()
    den = math.sqrt(float((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else 0.0


def mean_rank_correlation(gts: Sequence[np.ndarray], preds: Sequence[np.ndarray], crop: str = "none",
                          min_depth: float = 1e-3, max_depth: float = 80.0) -> float:
    """Mean over images of :func:`rank_correlation` on the pixels that :func:`evaluate_depth_maps` scores."""
    rhos = [rank_correlation(g, p) if g.size >= 2 else 0.0
            for g, p, _ in _scored_pixels(gts, preds, crop, min_depth, max_depth, False, empty="keep", clip=False)]
    return float(np.mean(rhos))
