"""A printable second marker: a 4×4 ArUco marker (OpenCV's ``cv2.aruco``), its four corners the points.

The ArUco marker sits centred on the same 0.25 m plate as Marker1 (1 px = 1 mm, the MarkerTexture
frame, 5.1 mm above the Marker frame), on a white quiet zone, so `render_view` draws it with
``texture=aruco_texture(...)`` and the servo loop tracks ``points=aruco_corners(...)``. Unlike the
centres of circles, corners of a square have no perspective bias: a detected corner is where the
camera model projects it.

Corner order is OpenCV's: the marker image's top-left, top-right, bottom-right, bottom-left
(clockwise in an image of the printed face).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray
from ..errors import MarkerNotFound, RangeError, ShapeError
from ._checks import whole
from .marker import texture_to_marker

__all__ = ["ARUCO_DICTIONARY", "ArucoDetection", "aruco_corners", "aruco_texture", "detect_aruco"]

ARUCO_DICTIONARY = "DICT_4X4_50"
"""The default OpenCV ArUco dictionary: 4×4 bits, 50 markers."""

_PLATE_PX = 250


def _dictionary(name: str) -> cv2.aruco.Dictionary:
    if not isinstance(name, str):
        raise ShapeError(f"dictionary: expected an OpenCV ArUco dictionary name (a str), got {name!r}")
    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int) or not name.startswith("DICT_"):
        raise RangeError(
            f"dictionary: expected an OpenCV ArUco dictionary name such as {ARUCO_DICTIONARY!r}, got {name!r}"
        )
    return cv2.aruco.getPredefinedDictionary(code)


def _check_side(side_px: int) -> int:
    return whole(side_px, "side_px", least=24, most=230, what="texture pixels (mm)")


@lru_cache(maxsize=16)
def _texture(marker_id: int, dictionary: str, side_px: int) -> NDArray[np.uint8]:
    d = _dictionary(dictionary)
    if not 0 <= marker_id < d.bytesList.shape[0]:
        raise RangeError(f"marker_id: expected 0..{d.bytesList.shape[0] - 1} for {dictionary}, got {marker_id}")
    code = cv2.aruco.generateImageMarker(d, marker_id, side_px)
    tex = np.full((_PLATE_PX, _PLATE_PX, 3), 255, dtype=np.uint8)
    start = (_PLATE_PX - side_px) // 2
    tex[start : start + side_px, start : start + side_px] = code[:, :, None]
    tex.setflags(write=False)
    return tex


def aruco_texture(marker_id: int = 0, *, dictionary: str = ARUCO_DICTIONARY, side_px: int = 100) -> NDArray[np.uint8]:
    """The ``(250, 250, 3)`` uint8 BGR plate texture: a white plate with the ArUco marker centred.

    Parameters
    ----------
    marker_id
        The marker's id in the dictionary.
    dictionary
        An OpenCV dictionary name (``"DICT_4X4_50"``, ...).
    side_px
        The marker's side in texture pixels, i.e. millimetres on the plate (default 100 mm), 24-230.

    Returns
    -------
    ndarray
        ``(250, 250, 3)`` uint8 BGR texture, read-only.

    Raises
    ------
    ShapeError
        If ``marker_id`` or ``side_px`` is not a whole number, or ``dictionary`` not a str.
    RangeError
        If ``dictionary`` is not an OpenCV ArUco dictionary, ``marker_id`` not one of its ids, or
        ``side_px`` outside 24-230.
    """
    _dictionary(dictionary)
    return _texture(whole(marker_id, "marker_id", least=0), dictionary, _check_side(side_px))


def aruco_corners(*, side_px: int = 100) -> FloatArray:
    """The marker's four outer corners in the Marker frame, in OpenCV's order.

    The corners are the outer edges of the marker's black border (texture coordinates at pixel
    edges, ``start - 0.5`` and ``start + side - 0.5``).

    Parameters
    ----------
    side_px
        The marker's side in texture pixels (mm), 24-230, as given to `aruco_texture`.

    Returns
    -------
    ndarray
        ``(4, 3)`` corners [m] in the Marker frame: the marker image's top-left, top-right,
        bottom-right, bottom-left.

    Raises
    ------
    ShapeError
        If ``side_px`` is not a whole number.
    RangeError
        If it is outside 24-230.
    """
    side = _check_side(side_px)
    start = (_PLATE_PX - side) // 2
    a, b = start - 0.5, start + side - 0.5
    return texture_to_marker(np.array([[a, a], [b, a], [b, b], [a, b]]))


@dataclass(frozen=True)
class ArucoDetection:
    """One ArUco marker found in an image.

    Attributes
    ----------
    centres
        ``(4, 2)`` corners [px], in OpenCV's order (named ``centres`` like `Detection`'s so the
        servo loop treats both markers alike).
    marker_id
        The decoded id.
    elapsed
        Detection time [s].
    """

    centres: FloatArray
    marker_id: int
    elapsed: float


@lru_cache(maxsize=4)
def _detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    return cv2.aruco.ArucoDetector(_dictionary(dictionary), params)


def detect_aruco(
    image: NDArray[np.uint8], *, marker_id: int | None = 0, dictionary: str = ARUCO_DICTIONARY
) -> ArucoDetection:
    """Find one ArUco marker's four corners with sub-pixel accuracy.

    Parameters
    ----------
    image
        ``(H, W, 3)`` uint8 BGR or ``(H, W)`` grey image.
    marker_id
        The id to look for (None: accept a single marker of any id).
    dictionary
        An OpenCV dictionary name.

    Returns
    -------
    ArucoDetection
        The ``(4, 2)`` corners [px] in OpenCV's order.

    Raises
    ------
    MarkerNotFound
        If no marker (of that id) is found, or several are and ``marker_id`` is None.
    ShapeError
        If ``image`` is not a uint8 ``(H, W, 3)`` or ``(H, W)`` array, ``marker_id`` not a whole number
        or None, or ``dictionary`` not a str.
    RangeError
        If ``marker_id`` < 0 or ``dictionary`` is not an OpenCV ArUco dictionary.
    """
    if (
        not isinstance(image, np.ndarray)
        or image.dtype != np.uint8
        or image.ndim not in (2, 3)
        or (image.ndim == 3 and image.shape[2] != 3)
        or 0 in image.shape
    ):
        raise ShapeError(
            f"image: expected a non-empty (H, W, 3) or (H, W) uint8 array, got {getattr(image, 'shape', image)}"
        )
    if marker_id is not None:
        marker_id = whole(marker_id, "marker_id", least=0)
    _dictionary(dictionary)
    t0 = time.perf_counter()
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = _detector(dictionary).detectMarkers(grey)
    elapsed = time.perf_counter() - t0
    if ids is None or len(ids) == 0:
        raise MarkerNotFound(f"no {dictionary} ArUco marker in the image")
    found = [int(i) for i in ids.ravel()]
    if marker_id is None:
        if len(found) != 1:
            raise MarkerNotFound(f"several ArUco markers {found}; give marker_id")
        k = 0
    else:
        if marker_id not in found:
            raise MarkerNotFound(f"ArUco marker {marker_id} not in the image (found {found})")
        if found.count(marker_id) > 1:
            raise MarkerNotFound(f"ArUco marker {marker_id} appears {found.count(marker_id)} times: ambiguous")
        k = found.index(marker_id)
    return ArucoDetection(np.asarray(corners[k], dtype=np.float64).reshape(4, 2), found[k], elapsed)
