"""Geometry of the RoVi1 ``Marker1`` plate and its texture.

The plate is 0.25 m × 0.25 m; its texture ``Marker1.ppm`` is 250 × 250 px, so
one texture pixel is 1 mm.  The texture sits on the plate through the
``MarkerTexture`` frame, ``Marker · Trans(0, 0, 0.0051) · Rz(180°)``.  Texture
pixel ``(c, r)`` (column, row; ``(0, 0)`` is the centre of the top-left pixel,
the plate centre is at ``(124.5, 124.5)``) lies at

* MarkerTexture ``(x_t, y_t, z_t) = ((c − 124.5)·0.001, −(r − 124.5)·0.001, 0)``,
* Marker ``(x_m, y_m, z_m) = (−(c − 124.5)·0.001, (r − 124.5)·0.001, 0.0051)``.

The four circles are reported in the detector's order: the red one (printed
top-left) first, then the printed top-right, bottom-right and bottom-left
ones, which is clockwise in an image that sees the printed face.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import FloatArray, as_float_array

__all__ = [
    "MARKER1_PIXEL_SIZE",
    "MARKER1_PLATE_SIZE",
    "MARKER1_TEXTURE_OFFSET",
    "Marker1Geometry",
    "marker1_circle_centres",
    "marker1_geometry",
    "marker1_plate_corners",
    "marker1_texture",
    "texture_to_marker",
]

MARKER1_PLATE_SIZE: float = 0.25
"""Side of the square plate [m]."""

MARKER1_PIXEL_SIZE: float = 0.001
"""Side of one texture pixel on the plate [m]."""

MARKER1_TEXTURE_OFFSET: float = 0.0051
"""Height of the textured face above the Marker frame's x-y plane, along its z axis [m]."""

_TEXTURE_SIZE = 250
_TEXTURE_CENTRE = (_TEXTURE_SIZE - 1) / 2.0  # 124.5


@functools.lru_cache(maxsize=1)
def marker1_texture() -> NDArray[np.uint8]:
    """The Marker1 texture shipped with qpservo.

    Returns
    -------
    ndarray
        ``(250, 250, 3)`` uint8 array, BGR, read-only.  Row 0 is the printed top.
    """
    data = (resources.files("qpservo") / "data/markers/Marker1.ppm").read_bytes()
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        raise RuntimeError("qpservo/data/markers/Marker1.ppm: cannot be decoded")
    img = np.asarray(decoded, dtype=np.uint8)
    if img.shape != (_TEXTURE_SIZE, _TEXTURE_SIZE, 3):
        raise RuntimeError(f"qpservo/data/markers/Marker1.ppm: expected a {_TEXTURE_SIZE}×{_TEXTURE_SIZE} colour image")
    img.setflags(write=False)
    return img


def texture_to_marker(pixels: ArrayLike) -> FloatArray:
    """Map texture pixel coordinates to points of the textured face in the Marker frame.

    Parameters
    ----------
    pixels
        ``(N, 2)`` array of ``(column, row)`` texture coordinates [texture px];
        ``(0, 0)`` is the centre of the top-left texture pixel.

    Returns
    -------
    ndarray
        ``(N, 3)`` points [m] in the Marker frame (``z = 0.0051``).
    """
    cr = as_float_array(pixels, "pixels", (None, 2), units="[texture px]")
    out = np.empty((cr.shape[0], 3))
    out[:, 0] = -(cr[:, 0] - _TEXTURE_CENTRE) * MARKER1_PIXEL_SIZE
    out[:, 1] = (cr[:, 1] - _TEXTURE_CENTRE) * MARKER1_PIXEL_SIZE
    out[:, 2] = MARKER1_TEXTURE_OFFSET
    return out


def texture_to_plane_matrix() -> FloatArray:
    """The 3×3 affine map from texture pixels ``(c, r, 1)`` to Marker-plane coordinates ``(x_m, y_m, 1)`` [m]."""
    s = MARKER1_PIXEL_SIZE
    return np.array([[-s, 0.0, s * _TEXTURE_CENTRE], [0.0, s, -s * _TEXTURE_CENTRE], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Marker1Geometry:
    """The circles of Marker1, measured from the texture file.

    Attributes
    ----------
    texture_centres
        ``(4, 2)`` circle centres in the texture [texture px], detector order.
    texture_radii
        ``(4,)`` circle radii [texture px] (from the anti-aliased area).
    centres
        ``(4, 3)`` circle centres in the Marker frame [m], detector order.
    radius
        Mean circle radius [m].
    """

    texture_centres: FloatArray
    texture_radii: FloatArray
    centres: FloatArray
    radius: float


@functools.lru_cache(maxsize=1)
def marker1_geometry() -> Marker1Geometry:
    """Measure the four circles of the Marker1 texture.

    Each pixel of the texture is a blend of the plate green ``(0, 255, 0)`` and
    a circle colour (pure red or pure blue), so ``1 − G/255`` is the circle
    coverage of that pixel; the centres are the coverage-weighted centroids
    and the radii come from the covered areas.

    Returns
    -------
    Marker1Geometry
        Arrays are read-only.  For the shipped file: red (70.04, 71.64), then
        (175.71, 71.63), (175.71, 177.23), (70.04, 177.23) texture px, radii
        35.56 px.
    """
    tex = marker1_texture().astype(np.float64)
    cover = 1.0 - tex[:, :, 1] / 255.0
    n, _, stats, _ = cv2.connectedComponentsWithStats((cover > 0.5).astype(np.uint8), connectivity=8)
    blobs = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] > 100]
    if len(blobs) != 4:
        raise RuntimeError(f"Marker1.ppm: expected 4 circles, found {len(blobs)}")
    rows, cols = np.mgrid[0:_TEXTURE_SIZE, 0:_TEXTURE_SIZE]
    centres = np.empty((4, 2))
    radii = np.empty(4)
    red = np.empty(4, dtype=bool)
    for k, i in enumerate(blobs):
        x, y, w, h = (int(v) for v in stats[i, :4])
        sl = (slice(max(y - 3, 0), y + h + 3), slice(max(x - 3, 0), x + w + 3))
        wgt = cover[sl]
        total = wgt.sum()
        centres[k] = ((wgt * cols[sl]).sum() / total, (wgt * rows[sl]).sum() / total)
        radii[k] = np.sqrt(total / np.pi)
        red[k] = tex[sl][:, :, 2].sum() > tex[sl][:, :, 0].sum()
    mid = _TEXTURE_CENTRE
    left = centres[:, 0] < mid
    top = centres[:, 1] < mid
    order = []
    for want_left, want_top in ((True, True), (False, True), (False, False), (True, False)):
        hit = np.flatnonzero((left == want_left) & (top == want_top))
        if hit.size != 1:
            raise RuntimeError("Marker1.ppm: expected one circle in each quadrant")
        order.append(int(hit[0]))
    if not red[order[0]] or red[order[1:]].any():
        raise RuntimeError("Marker1.ppm: expected the only red circle at the printed top-left")
    tc = centres[order]
    tr = radii[order]
    cm = texture_to_marker(tc)
    for a in (tc, tr, cm):
        a.setflags(write=False)
    return Marker1Geometry(
        texture_centres=tc, texture_radii=tr, centres=cm, radius=float(tr.mean() * MARKER1_PIXEL_SIZE)
    )


def marker1_circle_centres() -> FloatArray:
    """The four true circle centres in the Marker frame, in the detector's order.

    Returns
    -------
    ndarray
        ``(4, 3)`` centres [m]: red (printed top-left), printed top-right,
        bottom-right, bottom-left; ``z = 0.0051`` (the textured face).  Measured
        from the texture file by `marker1_geometry`; about
        ``(±0.0529, ∓0.0529, 0.0051)`` around a centre 1.6 mm off the plate centre.
    """
    return marker1_geometry().centres.copy()


def marker1_plate_corners() -> FloatArray:
    """The corners of the textured face in the Marker frame.

    Returns
    -------
    ndarray
        ``(4, 3)`` corners [m]: the printed top-left, top-right, bottom-right and
        bottom-left corners (texture coordinates −0.5 and 249.5).
    """
    lo, hi = -0.5, _TEXTURE_SIZE - 0.5
    return texture_to_marker([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])
