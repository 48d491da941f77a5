"""Marker pose from the four detected circle centres, and removal of the perspective bias.

A detector finds the centres of the circles' image *ellipses*; under
perspective these are not the projections of the circles' 3-D centres (see
`qpservo.vision.perspective_bias`).  Given the camera model, the pose of
the plate follows from the four centres by planar PnP (OpenCV's IPPE); the bias
at that pose is subtracted and the pose solved again, a few times.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_float_array
from ..camera import Camera
from ..errors import MarkerNotFound
from ._checks import camera_with_image, whole
from .marker import MARKER1_TEXTURE_OFFSET, marker1_geometry
from .render import perspective_bias

__all__ = ["MarkerPoseEstimate", "estimate_marker_pose"]

_EYE4 = np.eye(4)


@dataclass(frozen=True)
class MarkerPoseEstimate:
    """The Marker's pose in the camera frame, estimated from four ellipse centres.

    Attributes
    ----------
    pose
        ``(4, 4)`` camera-from-Marker (optical frame) [m].
    centres
        ``(4, 2)`` estimated projections of the circles' 3-D centres [px]:
        the given ellipse centres minus ``bias``.
    bias
        ``(4, 2)`` perspective bias at the estimated pose [px].
    depths
        ``(4,)`` depths of the circle centres [m].
    reprojection_rms
        RMS distance between ``centres`` and the projections of the centres at
        ``pose`` [px].
    """

    pose: FloatArray
    centres: FloatArray
    bias: FloatArray
    depths: FloatArray
    reprojection_rms: float


def _solve(camera: Camera, obj: FloatArray, img: FloatArray) -> FloatArray:
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.matrix, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise MarkerNotFound("no plate pose fits the four circle centres")
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
    return T


def estimate_marker_pose(camera: Camera, centres: ArrayLike, *, iterations: int = 3) -> MarkerPoseEstimate:
    """Estimate the Marker pose from the four ellipse centres, removing the perspective bias.

    Parameters
    ----------
    camera
        The camera model.
    centres
        ``(4, 2)`` ellipse centres [px] in the detector's order (red first,
        then clockwise), e.g. ``detect_marker1(image).centres``.
    iterations
        Bias-correction rounds; 0 treats the ellipse centres as projections.
        The bias is a small, smooth function of the pose, so 2-3 rounds
        converge to well below 0.01 px.

    Returns
    -------
    MarkerPoseEstimate

    Raises
    ------
    MarkerNotFound
        If no pose explains the centres (for example a degenerate layout).
    ShapeError
        If ``camera`` is not a `Camera`, ``centres`` not ``(4, 2)`` or ``iterations`` not a whole number.
    RangeError
        If ``iterations`` < 0.
    NonFiniteError
        If ``centres`` holds NaN or inf.
    """
    camera_with_image(camera, image=False)
    uv = as_float_array(centres, "centres", (4, 2), units="[px]")
    iterations = whole(iterations, "iterations", least=0, what="bias-correction rounds")
    geo = marker1_geometry()
    # IPPE wants the plane z = 0: solve in the textured face's frame, then shift back to the Marker frame
    obj = geo.centres.copy()
    obj[:, 2] = 0.0
    face = np.eye(4)
    face[2, 3] = MARKER1_TEXTURE_OFFSET
    inv_face = np.linalg.inv(face)
    corrected = uv.copy()
    bias = np.zeros((4, 2))
    T = _solve(camera, obj, corrected) @ inv_face
    for _ in range(iterations):
        try:
            bias = perspective_bias(camera, _EYE4, T)
        except ValueError as exc:  # a circle behind the camera at this pose
            raise MarkerNotFound(f"no plausible plate pose fits the four circle centres ({exc})") from exc
        corrected = uv - bias
        T = _solve(camera, obj, corrected) @ inv_face
    pts = geo.centres @ T[:3, :3].T + T[:3, 3]
    if (pts[:, 2] <= 0.0).any():
        raise MarkerNotFound("the estimated plate pose puts circles behind the camera")
    proj = camera.project(pts)[0]
    rms = float(np.sqrt(np.mean(np.sum((proj - corrected) ** 2, axis=1))))
    return MarkerPoseEstimate(pose=T, centres=corrected, bias=bias, depths=pts[:, 2].copy(), reprojection_rms=rms)
