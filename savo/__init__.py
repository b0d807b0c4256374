"""savo: self-supervised deep visual odometry (SfMLearner and the sequential
adversarial model of Li et al., ICCV 2019) on KITTI.

The package is a library with a thin command line over it (``savo.cli``); the
module map is in README.md ("Project layout"). The conventions every module
follows are in docs/conventions.md: poses ``T_a_b`` map frame b into frame a,
intrinsics in pixels of the stored image, depth in metres along z, flow in
pixels.
"""

__version__ = "0.1.0"

from savo.errors import SavoError  # noqa: E402,F401
