"""The KITTI drives kept out of training by default, and which raw drive an odometry sequence was cut from.

Conventions: a raw drive is named ``<date>_drive_<NNNN>`` (no ``_sync``, no date
folder); an odometry sequence by its two digits. :func:`drive_key` puts both
in one namespace (sequences 00-10 become their raw drives), so a raw training
set and an odometry test sequence (or the reverse) are compared drive by drive.
"""

from __future__ import annotations

from pathlib import Path
from typing import Tuple

#: The Eigen depth test split's 28 raw drives (its source: the file's header).
EIGEN_SCENES_FILE = Path(__file__).with_name("data") / "eigen_test_scenes.txt"
#: Why a drive of that list is left out of a train split (the summary and manifest.json say it).
EIGEN_REASON = "scene of the Eigen depth test split"

#: KITTI odometry sequences 00-10 and the raw drives they were cut from (the odometry devkit's readme).
ODOMETRY_RAW_DRIVES = {
    "00": "2011_10_03_drive_0027", "01": "2011_10_03_drive_0042", "02": "2011_10_03_drive_0034",
    "03": "2011_09_26_drive_0067", "04": "2011_09_30_drive_0016", "05": "2011_09_30_drive_0018",
    "06": "2011_09_30_drive_0020", "07": "2011_09_30_drive_0027", "08": "2011_09_30_drive_0028",
    "09": "2011_09_30_drive_0033", "10": "2011_09_30_drive_0034",
}


def eigen_test_scenes() -> Tuple[str, ...]:
    """The raw drives of the Eigen depth test split, from :data:`EIGEN_SCENES_FILE`."""
    from savo.prep.config import read_scene_list

    return read_scene_list(EIGEN_SCENES_FILE)


def drive_key(name: str) -> str:
    """``name`` (a raw drive folder, with or without date folder and ``_sync``, or an odometry sequence) as the
    raw drive it names: ``2011_09_26/2011_09_26_drive_0002_sync`` -> ``2011_09_26_drive_0002``, ``09`` ->
    ``2011_09_30_drive_0033``; other names are returned as they are."""
    base = str(name).rstrip("/").split("/")[-1]
    base = base.removesuffix("_sync")
    return ODOMETRY_RAW_DRIVES.get(base, base)
