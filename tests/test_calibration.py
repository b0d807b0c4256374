"""savo.calibration: the calibration files users have (OpenCV YAML/JSON, ROS camera_info, KITTI, 3x3 text)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from savo.calibration import guessed, read_calibration
from savo.errors import ConfigError
from savo.kitti import read_cam_to_cam

K = np.array([[500.5, 0.0, 319.25], [0.0, 498.0, 241.75], [0.0, 0.0, 1.0]])
D = [0.11, -0.21, 0.001, 0.002, 0.05]


def test_opencv_json_as_filestorage_writes_it(tmp_path):
    path = tmp_path / "calib.json"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([D]))
    fs.release()
    cam = read_calibration(path)
    np.testing.assert_array_equal(cam.K, K)
    assert cam.dist == tuple(D) and cam.size == (640, 480)


def test_plain_json_lists(tmp_path):
    path = tmp_path / "calib.json"
    path.write_text(json.dumps({"K": K.tolist(), "dist_coeffs": D[:4]}))
    cam = read_calibration(path)
    np.testing.assert_array_equal(cam.K, K)
    assert cam.dist == tuple(D[:4]) and cam.size is None


def test_ros_camera_info_yaml(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text("image_width: 640\nimage_height: 480\ncamera_name: phone\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                    f"  data: {K.ravel().tolist()}\ndistortion_model: plumb_bob\ndistortion_coefficients:\n"
                    f"  rows: 1\n  cols: 5\n  data: {D}\n")
    cam = read_calibration(path)
    np.testing.assert_array_equal(cam.K, K)
    assert cam.dist == tuple(D) and cam.size == (640, 480)


def test_zero_distortion_is_none(tmp_path):
    path = tmp_path / "c.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.release()
    assert read_calibration(path).dist == ()


def test_kitti_files(raw_calib, odometry_snippet):
    raw = read_calibration(raw_calib / "calib_cam_to_cam.txt")
    np.testing.assert_array_equal(raw.K, read_cam_to_cam(raw_calib / "calib_cam_to_cam.txt")["P_rect_02"][:, :3])
    assert raw.source.endswith("(P_rect_02)")
    odo = read_calibration(odometry_snippet / "sequences" / "s1" / "calib.txt")  # P0 and P1 only: P0
    np.testing.assert_allclose(odo.K, [[707.0912, 0, 601.8873], [0, 707.0912, 183.1104], [0, 0, 1]])
    assert odo.source.endswith("(P0)")


def test_nine_numbers_with_commas_and_comments(tmp_path):
    path = tmp_path / "K.txt"
    path.write_text("# my phone, 1920x1080\n[500.5, 0, 319.25,\n 0, 498, 241.75,\n 0, 0, 1]\n")
    np.testing.assert_array_equal(read_calibration(path).K, K)


def test_a_guess_by_hand():
    intr = guessed(90.0).at((640, 480), "frames/")
    f = 320.0 / math.tan(math.radians(45))
    np.testing.assert_allclose(intr.K, [[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]])
    assert not intr.distorted and intr.source == "guessed from a 90° horizontal field of view"


@pytest.mark.parametrize("body, problem", [
    ("camera_matrix: [1, 2", "cannot be parsed as an OpenCV calibration file"),
    ("focal: 500\n", "holds none of the keys camera_matrix, cameraMatrix, K"),
])
def test_bad_yaml(tmp_path, body, problem):
    path = tmp_path / "c.yaml"
    path.write_text(body)
    with pytest.raises(ConfigError) as info:
        read_calibration(path)
    assert str(info.value).startswith(f"{path}: {problem}") and "\n" not in str(info.value)


def test_distortion_of_a_count_opencv_does_not_take(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"camera_matrix": K.tolist(), "distortion_coefficients": [0.1, 0.2, 0.3]}))
    with pytest.raises(ConfigError, match="3 distortion coefficients, OpenCV's model takes 4, 5, 8, 12, 14"):
        read_calibration(path)


def test_a_missing_file_says_how_to_calibrate(tmp_path):
    with pytest.raises(ConfigError, match="calibration file not found; calibrate the camera once with OpenCV's "
                                          "chessboard calibration"):
        read_calibration(tmp_path / "nope.yaml")
