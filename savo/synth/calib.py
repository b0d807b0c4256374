"""KITTI-like calibration of the synthetic rig (values of the KITTI raw 2011-09-26 recordings).

Conventions: ``T_a_b`` maps points of frame b into frame a. The rendered
left colour camera is camera 2; camera 3 sits 0.53 m to its right; both are
rectified, so ``P_rect_0X = K [I | t_X]`` with ``t_X`` the offset of camera X
from rectified camera 0 (mainly along x). Every number is rounded to the 7
significant digits that KITTI's calibration files hold, so what is rendered
and what is read back from the files are the same numbers.
"""

from __future__ import annotations

import numpy as np

FX, FY, CX, CY = 721.5377, 721.5377, 609.5593, 172.854      # KITTI raw 2011-09-26 at 1242 x 375
BASE_SIZE = (1242, 375)
CAM_OFFSET_X = {0: 0.0, 1: -0.5371506, 2: 0.06216856, 3: -0.4705601}   # t_X along x, m
R_RECT_00 = np.array([[9.999239e-01, 9.837760e-03, -7.445048e-03],
                      [-9.869795e-03, 9.999421e-01, -4.278459e-03],
                      [7.402527e-03, 4.351614e-03, 9.999631e-01]])
_VELO_R = np.array([[7.533745e-03, -9.999714e-01, -6.166020e-04],
                    [1.480249e-02, 7.280733e-04, -9.998902e-01],
                    [9.998621e-01, 7.523790e-03, 1.480755e-02]])
_VELO_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])
_IMU_R = np.array([[9.999976e-01, 7.553071e-04, -2.035826e-03],
                   [-7.854027e-04, 9.998898e-01, -1.482298e-02],
                   [2.024406e-03, 1.482454e-02, 9.998881e-01]])
_IMU_T = np.array([-8.086759e-01, 3.195559e-01, -7.997231e-01])


def kitti_round(x: np.ndarray) -> np.ndarray:
    """Round to the ``%.6e`` precision of KITTI calibration files."""
    return np.vectorize(lambda v: float(f"{v:.6e}"))(np.asarray(x, np.float64))


def _rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def intrinsics(size: tuple[int, int]) -> np.ndarray:
    """3x3 K at ``size`` = (W, H): KITTI's scaled by W/1242 (fx, cx) and H/375 (fy, cy), rounded."""
    sx, sy = size[0] / BASE_SIZE[0], size[1] / BASE_SIZE[1]
    return kitti_round(np.array([[FX * sx, 0, CX * sx], [0, FY * sy, CY * sy], [0, 0, 1]]))


def projection(size: tuple[int, int], cam: int) -> np.ndarray:
    """3x4 ``P_rect_0{cam}`` = K [I | t] at ``size`` (rounded as written)."""
    K = intrinsics(size)
    P = np.zeros((3, 4))
    P[:, :3] = K
    P[0, 3] = K[0, 0] * CAM_OFFSET_X[cam]
    return kitti_round(P)


def T_cam_rect0(size: tuple[int, int], cam: int) -> np.ndarray:
    """4x4 offset of camera ``cam`` from rectified camera 0, as decoded from its written P."""
    P = projection(size, cam)
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


def T_cam0_velo() -> np.ndarray:
    """4x4 velodyne -> (unrectified) camera 0."""
    return _rt(_VELO_R, _VELO_T)


def T_velo_imu() -> np.ndarray:
    """4x4 IMU -> velodyne."""
    return _rt(_IMU_R, _IMU_T)


def R_rect_4x4() -> np.ndarray:
    """``R_rect_00`` as a 4x4 (camera 0 -> rectified camera 0)."""
    return _rt(R_RECT_00, np.zeros(3))


def T_cam_velo(size: tuple[int, int], cam: int) -> np.ndarray:
    """4x4 velodyne -> rectified camera ``cam``."""
    return T_cam_rect0(size, cam) @ R_rect_4x4() @ T_cam0_velo()


def T_cam_imu(size: tuple[int, int], cam: int) -> np.ndarray:
    """4x4 IMU -> rectified camera ``cam`` (what ``savo.kitti.raw_T_cam_imu`` decodes)."""
    return T_cam_velo(size, cam) @ T_velo_imu()


def cam_to_cam(size: tuple[int, int]) -> dict:
    """The keys of a raw ``calib_cam_to_cam.txt``, in KITTI's order (distortion-free, already rectified)."""
    K = intrinsics(size)
    out: dict = {"calib_time": "09-Jan-2012 13:57:47", "corner_dist": np.array([9.95e-02])}
    for cam in range(4):
        c = f"{cam:02d}"
        out[f"S_{c}"] = np.array(size, np.float64)
        out[f"K_{c}"] = K
        out[f"D_{c}"] = np.zeros(5)
        out[f"R_{c}"] = np.eye(3)
        out[f"T_{c}"] = np.array([CAM_OFFSET_X[cam], 0.0, 0.0])
        out[f"S_rect_{c}"] = np.array(size, np.float64)
        out[f"R_rect_{c}"] = R_RECT_00 if cam == 0 else np.eye(3)
        out[f"P_rect_{c}"] = projection(size, cam)
    return out


def odometry_calib(size: tuple[int, int]) -> dict:
    """``calib.txt`` of a synthetic odometry sequence, with camera 2 as the reference camera.

    P0 = P2 = K [I | 0]: "camera 0" coincides with the rendered left colour camera, so
    ``poses/NN.txt`` holds image_2 poses and ``savo.kitti.stream_poses`` returns them
    unchanged for image_2. P1 and P3 keep KITTI's baselines relative to their left camera.
    Tr maps velodyne points into this reference camera.
    """
    K = intrinsics(size)
    out = {}
    for cam, off in ((0, 0.0), (1, CAM_OFFSET_X[1] - CAM_OFFSET_X[0]), (2, 0.0),
                     (3, CAM_OFFSET_X[3] - CAM_OFFSET_X[2])):
        P = np.zeros((3, 4))
        P[:, :3] = K
        P[0, 3] = K[0, 0] * off
        out[f"P{cam}"] = P
    out["Tr"] = T_cam_velo(size, 2)
    return out
