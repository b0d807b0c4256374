"""The intrinsics of your own camera: read from a file, given as numbers, or guessed from a field of view.

Conventions (docs/conventions.md): K is 3×3 in pixels of the image it belongs
to, pixel centres at integer coordinates; distortion coefficients are OpenCV's
(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, τx, τy]]]]), dimensionless. A
calibration made at another resolution of the same aspect ratio is scaled by
the pixel-centre rule (:func:`savo.intrinsics.scale_intrinsics`). With
distortion, frames are undistorted to the pinhole camera
``cv2.getOptimalNewCameraMatrix(K, D, size, alpha=0)`` (every output pixel
sees the scene) before anything else, and that camera's K is the one stored.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from savo.errors import ConfigError, DataError, file_error

#: Keys of an OpenCV calibration file (YAML, XML, JSON) savo reads, first found wins.
MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K")
DISTORTION_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
#: Numbers of distortion coefficients OpenCV's camera model takes.
DISTORTION_COUNTS = (4, 5, 8, 12, 14)
#: Projections of a KITTI calibration file, first found wins (odometry calib.txt, then raw calib_cam_to_cam.txt).
KITTI_KEYS = ("P2", "P0", "P3", "P1", "P_rect_02", "P_rect_00", "P_rect_03", "P_rect_01")
#: How to get intrinsics: the sentence every "no intrinsics" error ends with.
HOW_TO_CALIBRATE = ("calibrate the camera once with OpenCV's chessboard calibration (docs/own-data.md) and pass "
                    "--intrinsics calib.yaml, or give --fx --fy --cx --cy in pixels")


@dataclass(frozen=True)
class Intrinsics:
    """The camera of frames of ``size`` (W, H): ``K`` of the frames as decoded, ``dist`` its distortion
    coefficients (empty: none), ``K_new`` the camera of the frames after undistortion (``K`` when there is
    none), and ``source`` saying where it came from."""

    K: np.ndarray
    dist: Tuple[float, ...]
    K_new: np.ndarray
    size: Tuple[int, int]
    source: str

    @property
    def distorted(self) -> bool:
        return bool(self.dist)

    def undistort_maps(self):
        """The ``cv2.remap`` maps (fixed-point) from the decoded frames to the undistorted ones."""
        import cv2

        return cv2.initUndistortRectifyMap(self.K, np.asarray(self.dist, np.float64), None, self.K_new,
                                           tuple(self.size), cv2.CV_16SC2)

    def record(self) -> Dict[str, Any]:
        """JSON-ready description (for the manifest)."""
        out: Dict[str, Any] = {"source": self.source, "size": list(self.size),
                               "K": np.asarray(self.K, float).round(6).tolist()}
        if self.distorted:
            out["distortion"] = [float(v) for v in self.dist]
            out["K_undistorted"] = np.asarray(self.K_new, float).round(6).tolist()
        return out


@dataclass(frozen=True)
class Camera:
    """What was said about the camera: ``K`` (3×3, at ``size`` when known, else at the frames' size) and
    ``dist``, or ``fov`` (a horizontal field of view in degrees, for a guess); ``source`` names it."""

    K: Optional[np.ndarray]
    dist: Tuple[float, ...] = ()
    size: Optional[Tuple[int, int]] = None
    fov: Optional[float] = None
    source: str = ""

    def at(self, size: Tuple[int, int], frames: "Path | str") -> Intrinsics:
        """The intrinsics of the frames of ``frames`` (a file or folder, for messages), which are ``size``."""
        w, h = (int(v) for v in size)
        if self.K is None:
            f = 0.5 * w / math.tan(math.radians(self.fov) / 2)
            K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
            return Intrinsics(K, (), K, (w, h), self.source)
        K, source = np.array(self.K, np.float64), self.source
        if self.size is not None and tuple(self.size) != (w, h):
            cw, ch = self.size
            if abs((w / cw) / (h / ch) - 1) > 0.01:
                raise ConfigError(f"{self.source}: the calibration is for {cw}x{ch} frames but {frames} holds "
                                  f"{w}x{h} ones, another aspect ratio (cropped or rotated); calibrate at the "
                                  "footage's resolution and orientation.")
            from savo.intrinsics import scale_intrinsics

            K = scale_intrinsics(K, w / cw, h / ch)
            source += f" (scaled from {cw}x{ch})"
        cx, cy = K[0, 2], K[1, 2]
        if not (0 <= cx <= w - 1 and 0 <= cy <= h - 1):
            raise ConfigError(f"{self.source}: the principal point ({cx:g}, {cy:g}) lies outside the {w}x{h} frames "
                              f"of {frames}, so the calibration is for another resolution or orientation; "
                              "calibrate at the footage's resolution (or state image_width and image_height in "
                              "the file, and savo scales it).")
        if not self.dist:
            return Intrinsics(K, (), K, (w, h), source)
        import cv2

        K_new, _ = cv2.getOptimalNewCameraMatrix(K, np.asarray(self.dist, np.float64), (w, h), 0.0)
        return Intrinsics(K, tuple(self.dist), np.asarray(K_new, np.float64), (w, h), source)


def check_matrix(K: Any, where: str) -> np.ndarray:
    """``K`` as a float64 3×3 camera matrix; ConfigError naming ``where`` unless it is one
    (upper triangular, last row 0 0 1, positive focal lengths)."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ConfigError(f"{where}: the camera matrix has {K.size} numbers ({'x'.join(map(str, K.shape))}), "
                          "not 3x3; write it as three rows: fx 0 cx / 0 fy cy / 0 0 1.")
    if not np.isfinite(K).all() or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        rows = " / ".join(" ".join(f"{v:g}" for v in row) for row in K)
        raise ConfigError(f"{where}: {rows} is not a camera matrix; "
                          "write it as three rows fx 0 cx / 0 fy cy / 0 0 1 with positive fx and fy in pixels.")
    return K


def _distortion(values: Any, where: str) -> Tuple[float, ...]:
    d = np.asarray(values, np.float64).ravel()
    if d.size not in DISTORTION_COUNTS or not np.isfinite(d).all():
        raise ConfigError(f"{where}: {d.size} distortion coefficients, OpenCV's model takes "
                          f"{', '.join(map(str, DISTORTION_COUNTS))}; give them as calibrateCamera returns them.")
    return tuple(float(v) for v in d) if np.any(d != 0) else ()


def _size(width: Any, height: Any) -> Optional[Tuple[int, int]]:
    if width is None or height is None:
        return None
    return int(width), int(height)


def from_values(fx: float, fy: float, cx: float, cy: float) -> Camera:
    """The camera of ``--fx --fy --cx --cy`` (pixels of the frames as they are)."""
    where = "--fx/--fy/--cx/--cy"
    return Camera(check_matrix([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], where), source=where)


def guessed(fov: float) -> Camera:
    """The pinhole camera of a horizontal field of view ``fov`` (degrees), principal point at the centre."""
    if not 10 <= fov <= 170:
        raise ConfigError(f"--guess-intrinsics {fov:g} is not a horizontal field of view in degrees between 10 and "
                          "170; a phone's main camera films about 65-75 degrees across.")
    return Camera(None, fov=float(fov), source=f"guessed from a {fov:g}° horizontal field of view")


def read_calibration(path: "Path | str") -> Camera:
    """The camera of a calibration file: an OpenCV file (.yaml, .yml, .xml, .json with camera_matrix and
    distortion coefficients, and optionally image_width / image_height), a KITTI calib.txt or
    calib_cam_to_cam.txt (``P2``, else ``P0`` …: :data:`KITTI_KEYS`), or a text file of the 9 numbers of K."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "calibration file not found", fix=HOW_TO_CALIBRATE, cls=ConfigError)
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            values = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise file_error(path, f"is not readable JSON ({exc})", fix="write it as OpenCV's FileStorage does",
                             cls=ConfigError) from None
        return _from_mapping(values, path)
    if suffix in (".yaml", ".yml", ".xml"):
        return _from_mapping(_read_filestorage(path), path)
    return _from_text(path)


def _read_filestorage(path: Path) -> Dict[str, Any]:
    """The top-level keys savo reads of an OpenCV FileStorage file, as numbers and lists."""
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as exc:  # cv2.error, or a SystemError wrapping it, for a file that does not parse
        raise file_error(path, f"cannot be parsed as an OpenCV calibration file ({str(exc).splitlines()[-1][:120]})",
                         fix="write it with cv2.FileStorage (camera_matrix, distortion_coefficients)",
                         cls=ConfigError) from None
    try:
        found = {}
        for key in MATRIX_KEYS + DISTORTION_KEYS + ("image_width", "image_height"):
            node = fs.getNode(key)
            if not node.empty():
                found[key] = _node_value(node)
        return found
    finally:
        fs.release()


def _node_value(node) -> Any:
    if node.isMap():
        keys = node.keys()
        if "dt" in keys:  # !!opencv-matrix
            return node.mat()
        if "data" in keys:  # ROS camera_info: rows, cols, data
            return _node_value(node.getNode("data"))
        return None
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    return node.real()


def _matrix_value(value: Any) -> Any:
    """Numbers of a matrix given as nested lists, a flat list or OpenCV's JSON matrix (rows, cols, data)."""
    if isinstance(value, dict):
        return value.get("data")
    return value


def _from_mapping(values: Any, path: Path) -> Camera:
    where = str(path)
    if not isinstance(values, dict):
        raise file_error(path, "holds no camera_matrix", fix="write it with cv2.FileStorage or as a JSON object "
                         "with camera_matrix and distortion_coefficients", cls=ConfigError)
    key = next((k for k in MATRIX_KEYS if values.get(k) is not None), None)
    if key is None:
        raise file_error(path, f"holds none of the keys {', '.join(MATRIX_KEYS)}",
                         fix="store the camera matrix as camera_matrix (as OpenCV's calibration sample does)",
                         cls=ConfigError)
    try:
        K = np.asarray(_matrix_value(values[key]), np.float64)
    except (TypeError, ValueError):
        raise file_error(path, f"{key} is not a matrix of numbers", fix="write it as a 3x3 matrix",
                         cls=ConfigError) from None
    if K.ndim == 1 and K.size == 9:
        K = K.reshape(3, 3)
    dkey = next((k for k in DISTORTION_KEYS if values.get(k) is not None), None)
    dist = _distortion(_matrix_value(values[dkey]), where) if dkey else ()
    return Camera(check_matrix(K, where), dist, _size(values.get("image_width"), values.get("image_height")),
                  source=where)


def _from_text(path: Path) -> Camera:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise file_error(path, f"cannot be read as text ({type(exc).__name__})", fix=HOW_TO_CALIBRATE,
                         cls=ConfigError) from None
    if re.search(r"^\s*(P[0-3]|P_rect_0[0-3])\s*:", text, re.M):
        return _from_kitti(path, text)
    body = " ".join(line.split("#", 1)[0] for line in text.splitlines())  # "#" starts a comment
    fields = [t for t in re.split(r"[\s,;\[\]]+", body) if t]
    try:
        numbers = [float(t) for t in fields]
    except ValueError:
        raise file_error(path, "is neither a KITTI calibration (P0: … lines) nor the 9 numbers of a 3x3 matrix",
                         fix="write K as three rows: fx 0 cx / 0 fy cy / 0 0 1", cls=ConfigError) from None
    if len(numbers) != 9:
        raise ConfigError(f"{path}: holds {len(numbers)} numbers, but a 3x3 camera matrix has 9; write K as three "
                          "rows: fx 0 cx / 0 fy cy / 0 0 1.")
    return Camera(check_matrix(np.reshape(numbers, (3, 3)), str(path)), source=str(path))


def _from_kitti(path: Path, text: str) -> Camera:
    from savo.kitti import read_cam_to_cam, read_odometry_calib

    try:
        entries = read_cam_to_cam(path) if "P_rect_0" in text else read_odometry_calib(path)
    except DataError as exc:
        raise ConfigError(str(exc)) from None
    key = next((k for k in KITTI_KEYS if k in entries), None)
    if key is None:
        raise file_error(path, "holds no projection P0..P3 or P_rect_00..03", fix=HOW_TO_CALIBRATE, cls=ConfigError)
    return Camera(check_matrix(np.asarray(entries[key], np.float64)[:, :3], f"{path} {key}"),
                  source=f"{path} ({key})")
