"""Hip joint centre from the ASIS marker.

Neptune & Hull (1995) located the hip joint centre of seated cyclists from a marker on the anterior superior
iliac spine (ASIS) with a fixed offset in the pelvis, the pelvis being nearly fixed in seated pedaling. We use
the same idea with the offset of the Delp et al. (1990) pelvis: the hip centre lies 70.7 mm posterior and
66.1 mm inferior of the ASIS (the origin of the Delp/gait2392 pelvis frame is the ASIS midpoint, whose
sagittal projection is the ASIS marker), scaled by the rider's height relative to the model's 1.80 m, and
rotated by the pelvis's anterior tilt on the saddle.

``HJC = ASIS + (h / h_ref) R(-tilt) d``,  with ``d = (offset_x_m, offset_y_m)`` in the upright pelvis frame and
``R(-tilt)`` a clockwise rotation (anterior tilt turns the pelvis clockwise seen from the right).

The default anterior tilt of 20 deg is an estimate for a seated road position (pelvis anterior tilt relative to
standing is reported at 10-30 deg across hand positions); it is a named parameter, so a lab with its own
estimate passes it. The sample-data generator places its ASIS markers with this same model, so on the sample
data the hip centre is recovered exactly up to marker noise; on real data its error is that of the offset model.

References
----------
Neptune RR, Hull ML (1995) Accuracy assessment of methods for determining hip movement in seated cycling.
J Biomech 28:423-437.
Delp SL, Loan JP, Hoy MG, Zajac FE, Topp EL, Rosen JM (1990) An interactive graphics-based model of the lower
extremity to study orthopaedic surgical procedures. IEEE Trans Biomed Eng 37:757-767.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class HipCentreModel:
    """Parameters of the ASIS-offset hip joint centre model (see the module docstring)."""

    offset_x_m: float = -0.0707
    offset_y_m: float = -0.0661
    reference_height_m: float = 1.80
    pelvis_tilt_deg: float = 20.0

    def offset_xy(self, *, height_m: float) -> np.ndarray:
        """Global-frame offset ASIS -> hip joint centre (m), shape (2,)."""
        s = height_m / self.reference_height_m
        a = -np.deg2rad(self.pelvis_tilt_deg)
        c, sn = np.cos(a), np.sin(a)
        d = np.array([self.offset_x_m, self.offset_y_m]) * s
        return np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1]])


DEFAULT_HIP_CENTRE_MODEL = HipCentreModel()  # a module-level default (frozen), not a call in a signature


def hip_joint_centre_from_asis(asis_xy, /, *, height_m: float, model: HipCentreModel = DEFAULT_HIP_CENTRE_MODEL):
    """Hip joint centre trajectory (n, 2) from the ASIS marker trajectory (n, 2), metres."""
    return np.asarray(asis_xy, dtype=float) + model.offset_xy(height_m=height_m)


def asis_from_hip_joint_centre(hjc_xy, /, *, height_m: float, model: HipCentreModel = DEFAULT_HIP_CENTRE_MODEL):
    """Inverse of :func:`hip_joint_centre_from_asis` (used to place synthetic ASIS markers)."""
    return np.asarray(hjc_xy, dtype=float) - model.offset_xy(height_m=height_m)
