"""Classical monocular VO baseline: ORB features, essential matrix with RANSAC, recoverPose.

Conventions: poses are T_w_c (camera-to-world), the first frame is the world
(identity). For each consecutive pair (prev, cur) OpenCV's ``recoverPose`` gives
``[R | t]`` mapping points of camera prev into camera cur (T_cur_prev); the
trajectory is ``T_w_c[t] = T_w_c[t-1] @ inv(T_cur_prev)``. Monocular VO has no
metric scale: every step's translation has unit length and the evaluation's
alignment (sim3 / scale, or the snippet scale) supplies the scale. No ground
truth is used inside the VO.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from savo.errors import DataError, file_error


@dataclass(frozen=True)
class OrbResult:
    """Output of :func:`orb_vo_run`.

    poses: (N, 4, 4) float64 T_w_c, unit translation per step.
    fallback_frames: frames whose motion could not be estimated (too few matches
        or inliers, or a degenerate essential matrix); they repeat the previous
        measured step's motion (identity before the first).
    still_frames: frames whose matches show no parallax (median displacement under
        ``min_parallax_px``): the camera stood still, the step is the identity.
    matches, inliers: per step (N − 1) counts of ratio-tested matches and pose inliers.
    """

    poses: np.ndarray
    fallback_frames: tuple
    still_frames: tuple
    matches: np.ndarray
    inliers: np.ndarray


def _read_gray(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise file_error(path, "cannot be read as an image", fix="check that the file is a whole PNG or JPEG")
    return img


STILL = "still"  # marker of a step whose matches show no parallax


def _relative_motion(kp_prev, des_prev, kp_cur, des_cur, K: np.ndarray, ratio: float,
                     min_matches: int, ransac_px: float, min_parallax_px: float):
    """Return (T_cur_prev, None or STILL, n_matches, n_inliers) for one frame pair.

    None: too few matches or inliers, or a degenerate essential matrix. STILL: the
    median displacement of the matches is below ``min_parallax_px``, so the camera did
    not move (a stop); the essential matrix of such a pair is undefined.
    """
    import cv2

    if des_prev is None or des_cur is None or len(kp_prev) < 2 or len(kp_cur) < 2:
        return None, 0, 0
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    pairs = matcher.knnMatch(des_prev, des_cur, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    if len(good) < min_matches:
        return None, len(good), 0
    pts_prev = np.float64([kp_prev[m.queryIdx].pt for m in good])
    pts_cur = np.float64([kp_cur[m.trainIdx].pt for m in good])
    if np.median(np.linalg.norm(pts_cur - pts_prev, axis=1)) < min_parallax_px:
        return STILL, len(good), len(good)
    try:
        E, mask = cv2.findEssentialMat(pts_prev, pts_cur, K, method=cv2.RANSAC, prob=0.999, threshold=ransac_px)
        if E is None or E.shape != (3, 3):
            return None, len(good), 0
        n_in, R, t, _ = cv2.recoverPose(E, pts_prev, pts_cur, K, mask=mask)
    except cv2.error:  # a degenerate configuration inside the 5-point solver
        return None, len(good), 0
    if n_in < min_matches:
        return None, len(good), int(n_in)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t.ravel() / max(np.linalg.norm(t), 1e-12)
    return T, len(good), int(n_in)


def orb_vo_run(image_paths: Sequence[Path], K: np.ndarray, *, n_features: int = 3000, ratio: float = 0.75,
               min_matches: int = 30, ransac_px: float = 0.5, min_parallax_px: float = 0.5,
               progress: bool = True) -> OrbResult:
    """Run monocular ORB VO over frames in order; see the module docstring for conventions.

    ``K`` is the 3×3 intrinsic matrix in pixels of the images as stored.
    ``ratio`` is Lowe's ratio test on the two nearest Hamming neighbours;
    ``min_matches`` the fewest ratio-tested matches and pose inliers accepted;
    ``ransac_px`` the RANSAC inlier distance in pixels (0.5 px: with 1 px, forward
    motion on the KITTI snippets often decomposes into a sideways translation);
    ``min_parallax_px`` the median match displacement below which the camera is
    taken to stand still (identity step, counted in ``still_frames``).
    """
    import cv2
    from tqdm import tqdm

    paths = [Path(p) for p in image_paths]
    if len(paths) < 2:
        raise DataError(f"ORB VO needs at least 2 frames and got {len(paths)}; give a sequence with more frames.")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise DataError(f"The intrinsic matrix has shape {K.shape}; pass a 3×3 K in pixels.")
    orb = cv2.ORB_create(nfeatures=n_features)
    poses = np.tile(np.eye(4), (len(paths), 1, 1))
    last_motion = np.eye(4)  # T_cur_prev of the previous step
    fallbacks, still, matches, inliers = [], [], [], []
    kp_prev, des_prev = orb.detectAndCompute(_read_gray(paths[0]), None)
    for i in tqdm(range(1, len(paths)), desc="ORB VO", unit="frame", disable=not progress):
        kp_cur, des_cur = orb.detectAndCompute(_read_gray(paths[i]), None)
        motion, n_match, n_in = _relative_motion(kp_prev, des_prev, kp_cur, des_cur, K, ratio,
                                                  min_matches, ransac_px, min_parallax_px)
        if motion is STILL:
            still.append(i)
            motion = np.eye(4)
        elif motion is None:
            fallbacks.append(i)
            motion = last_motion
        else:
            last_motion = motion
        poses[i] = poses[i - 1] @ np.linalg.inv(motion)
        matches.append(n_match)
        inliers.append(n_in)
        kp_prev, des_prev = kp_cur, des_cur
    return OrbResult(poses=poses, fallback_frames=tuple(fallbacks), still_frames=tuple(still),
                     matches=np.asarray(matches), inliers=np.asarray(inliers))


def orb_vo(image_paths: Sequence[Path], K: np.ndarray, progress: bool = True,
           **options: Optional[float]) -> np.ndarray:
    """(N, 4, 4) T_w_c of :func:`orb_vo_run` (unit-less scale, one unit per step)."""
    return orb_vo_run(image_paths, K, progress=progress, **options).poses
