"""Render the camera's view of the Marker1 plate.

The texture is mapped onto the plate's plane by the homography of the pinhole
model, ``H = K · [r1 r2 t'] · A``, where ``[r1 r2 t']`` are the first two
columns of the camera-from-marker rotation and the position of the textured
face's centre, and ``A`` maps texture pixels to plate coordinates (see
`qpservo.vision.marker`).  OpenCV's ``warpPerspective`` samples the
texture at ``H⁻¹ · (u, v, 1)`` for every image pixel ``(u, v)``; both use pixel
centres at whole numbers, the same convention as `qpservo.camera.Camera`,
so the rendering is consistent with ``Camera.project`` to the pixel.

Perspective bias
----------------
The image of a circle is an ellipse whose centre is *not* the projection of the
circle's centre: the near half of the circle looks larger than the far half.
A detector that finds ellipse centres (as `qpservo.vision.detect_marker1`
does, and as the 2016 centroid detectors did) therefore differs from
``Camera.project(centre)`` by this bias, which `perspective_bias` computes
exactly from the projected conic.  It is zero for a plate parallel to the
image plane and grows with the tilt and as the plate comes closer (largest of the
four circles; plate centred in the view and tilted about the camera x axis; printed by
``python -m benchmarks.vision``):

| distance | tilt 10° | tilt 20° | tilt 40° |
|----------|----------|----------|----------|
| 0.3 m    | 2.3 px   | 4.7 px   | 8.5 px   |
| 0.5 m    | 0.77 px  | 1.5 px   | 2.6 px   |
| 1.0 m    | 0.19 px  | 0.36 px  | 0.57 px  |

Over random poses at 0.3-1.0 m with tilts up to 40° its median is about 0.6 px
(the same benchmark).
`qpservo.vision.estimate_marker_pose` removes it from a detection.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import FloatArray, as_float_array
from ..camera import Camera
from ..errors import DepthError, RangeError, ShapeError
from ._checks import camera_with_image, real, whole
from .marker import (
    MARKER1_TEXTURE_OFFSET,
    marker1_geometry,
    marker1_plate_corners,
    marker1_texture,
    texture_to_plane_matrix,
)

__all__ = [
    "MAX_BLUR",
    "camera_from_marker",
    "check_blur",
    "marker_homography",
    "perspective_bias",
    "projected_circle_centres",
    "projected_ellipse_centres",
    "render_view",
]

_NEAR = 0.01  # near clipping distance [m]
_EYE3 = np.eye(3)
_NOISE_BANK_EXTRA = 1 << 20  # random offsets into the noise bank

Background = tuple[int, int, int] | NDArray[np.uint8]


def _as_pose(pose: ArrayLike, name: str) -> FloatArray:
    """Check a 4×4 homogeneous rigid transform."""
    T = as_float_array(pose, name, (4, 4), units="(homogeneous world-from-frame transform)")
    if abs(T[3, 0]) + abs(T[3, 1]) + abs(T[3, 2]) + abs(T[3, 3] - 1.0) > 1e-9:
        raise ShapeError(f"{name}: expected a homogeneous transform with last row (0, 0, 0, 1), got {T[3].tolist()}")
    R = T[:3, :3]
    if float(np.abs(R.T @ R - _EYE3).max()) > 1e-6 or np.linalg.det(R) <= 0.0:
        raise ShapeError(f"{name}: expected a rotation in the top-left 3×3 block (orthonormal, det +1)")
    return T


def _rigid_inverse(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def camera_from_marker(camera_pose: ArrayLike, marker_pose: ArrayLike) -> FloatArray:
    """The marker's pose in the camera's optical frame.

    Parameters
    ----------
    camera_pose
        ``(4, 4)`` world-from-camera (optical frame: x right, y down, z forward).
    marker_pose
        ``(4, 4)`` world-from-Marker.

    Returns
    -------
    ndarray
        ``(4, 4)`` camera-from-Marker [m].

    Raises
    ------
    ShapeError
        If a pose is not a ``(4, 4)`` rigid transform.
    NonFiniteError
        If a pose holds NaN or inf.
    """
    Twc = _as_pose(camera_pose, "camera_pose")
    Twm = _as_pose(marker_pose, "marker_pose")
    return _rigid_inverse(Twc) @ Twm


def _homography(camera: Camera, Tcm: FloatArray) -> FloatArray:
    """Texture pixel ``(c, r, 1)`` → image pixel (homogeneous), for camera-from-marker ``Tcm``."""
    R = Tcm[:3, :3]
    t_face = Tcm[:3, 3] + MARKER1_TEXTURE_OFFSET * R[:, 2]
    P = np.column_stack((R[:, 0], R[:, 1], t_face))
    return camera.matrix @ P @ texture_to_plane_matrix()


def marker_homography(camera: Camera, camera_pose: ArrayLike, marker_pose: ArrayLike) -> FloatArray:
    """Homography from Marker1 texture pixels to image pixels.

    Parameters
    ----------
    camera
        The camera model.
    camera_pose, marker_pose
        ``(4, 4)`` world-from-camera (optical frame) and world-from-Marker.

    Returns
    -------
    ndarray
        ``(3, 3)`` ``H``: ``H · (c, r, 1)`` is the image pixel ``(u, v)`` [px]
        (homogeneous) of texture pixel ``(c, r)``.  Valid only where the textured
        face is in front of the camera.
    """
    camera_with_image(camera, image=False)
    return _homography(camera, camera_from_marker(camera_pose, marker_pose))


def projected_circle_centres(camera: Camera, camera_pose: ArrayLike, marker_pose: ArrayLike) -> FloatArray:
    """Where the camera model projects the four circles' 3-D centres.

    Parameters
    ----------
    camera
        The camera model (`qpservo.camera.Camera`).
    camera_pose, marker_pose
        ``(4, 4)`` world-from-camera (optical frame) and world-from-Marker.

    Returns
    -------
    ndarray
        ``(4, 2)`` pixels [px], detector order (red first, then clockwise as printed).

    Raises
    ------
    DepthError
        If a centre is not in front of the camera.
    """
    camera_with_image(camera, image=False)
    Tcm = camera_from_marker(camera_pose, marker_pose)
    pts = marker1_geometry().centres @ Tcm[:3, :3].T + Tcm[:3, 3]
    return camera.project(pts)[0]


def projected_ellipse_centres(camera: Camera, camera_pose: ArrayLike, marker_pose: ArrayLike) -> FloatArray:
    """Exact centres of the image ellipses of the four circles.

    The circle of texture radius ``ρ`` around ``c0`` is the conic ``Q`` in
    texture coordinates; its image is ``H⁻ᵀ Q H⁻¹`` and its centre solves the
    conic's linear part.  This is what an ellipse-fitting detector measures.

    Parameters
    ----------
    camera
        The camera model (`qpservo.camera.Camera`).
    camera_pose, marker_pose
        ``(4, 4)`` world-from-camera (optical frame) and world-from-Marker.

    Returns
    -------
    ndarray
        ``(4, 2)`` ellipse centres [px], detector order.

    Raises
    ------
    DepthError
        If a circle is not entirely in front of the camera (its image is then
        not an ellipse).
    """
    camera_with_image(camera, image=False)
    Tcm = camera_from_marker(camera_pose, marker_pose)
    geo = marker1_geometry()
    pts = geo.centres @ Tcm[:3, :3].T + Tcm[:3, 3]
    z_min = pts[:, 2] - geo.radius * np.hypot(Tcm[2, 0], Tcm[2, 1])
    if (z_min <= 0.0).any():
        raise DepthError(
            f"marker_pose: expected every circle in front of the camera; nearest depths {z_min.tolist()} m"
        )
    Hinv = np.linalg.inv(_homography(camera, Tcm))
    out = np.empty((4, 2))
    for k in range(4):
        c0, r0 = geo.texture_centres[k]
        rho = geo.texture_radii[k]
        Q = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [-c0, -r0, c0 * c0 + r0 * r0 - rho * rho]])
        Qi = Hinv.T @ Q @ Hinv
        out[k] = np.linalg.solve(Qi[:2, :2], -Qi[:2, 2])
    return out


def perspective_bias(camera: Camera, camera_pose: ArrayLike, marker_pose: ArrayLike) -> FloatArray:
    """Image-ellipse centre minus projected circle centre, for the four circles.

    Parameters
    ----------
    camera
        The camera model (`qpservo.camera.Camera`).
    camera_pose, marker_pose
        ``(4, 4)`` world-from-camera (optical frame) and world-from-Marker.

    Returns
    -------
    ndarray
        ``(4, 2)`` bias [px], detector order.  Subtract it from a detection to
        estimate the projections of the 3-D centres.

    Raises
    ------
    DepthError
        If a circle is not entirely in front of the camera.
    """
    return projected_ellipse_centres(camera, camera_pose, marker_pose) - projected_circle_centres(
        camera, camera_pose, marker_pose
    )


def _clip_near(points: FloatArray, near: float) -> FloatArray:
    """Clip a convex polygon ``(N, 3)`` (optical frame) to ``z >= near`` (Sutherland-Hodgman)."""
    out: list[FloatArray] = []
    n = points.shape[0]
    for i in range(n):
        a, b = points[i], points[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.empty((0, 3))


def check_background(camera: Camera, background: object) -> Background:
    """``background`` checked for `render_view` with ``camera`` (internal).

    Returns
    -------
    A ``(B, G, R)`` tuple of ints, or the ``(height, width, 3)`` uint8 image itself.

    Raises
    ------
    ShapeError
        If it is neither a colour of three numbers nor a uint8 image of the camera's size.
    RangeError
        If a colour value is outside 0..255.
    """
    h, w = camera.height, camera.width
    if isinstance(background, np.ndarray) and background.ndim == 3:
        if background.dtype != np.uint8 or background.shape != (h, w, 3):
            got = f"{background.dtype} {background.shape}"
            raise ShapeError(f"background: expected a uint8 BGR image of shape ({h}, {w}, 3), got {got}")
        return background
    try:
        values = list(background)  # type: ignore[call-overload]
    except TypeError:
        values = []
    if len(values) != 3:
        raise ShapeError(f"background: expected a (B, G, R) colour or a ({h}, {w}, 3) uint8 image, got {background!r}")
    colour = tuple(whole(c, "background", what="a colour value 0..255") for c in values)
    if not all(0 <= c <= 255 for c in colour):
        raise RangeError(f"background: expected a (B, G, R) colour with values in 0..255, got {background!r}")
    return colour  # type: ignore[return-value]


def _fill_background(camera: Camera, background: Background, out: NDArray[np.uint8] | None) -> NDArray[np.uint8]:
    """Return ``out`` (or a new image) filled with the (checked) background."""
    h, w = camera.height, camera.width
    if out is not None and (
        not isinstance(out, np.ndarray)
        or out.dtype != np.uint8
        or out.shape != (h, w, 3)
        or not out.flags.writeable
        or not out.flags.c_contiguous  # OpenCV draws into contiguous images only
    ):
        raise ShapeError(f"out: expected a writeable, C-contiguous uint8 array of shape ({h}, {w}, 3)")
    if isinstance(background, np.ndarray):
        src = background
    else:
        assert h is not None and w is not None
        src = _plain_background(h, w, tuple(int(c) for c in background))
    if out is None:
        return src.copy()
    if not np.shares_memory(out, src):
        np.copyto(out, src)
    return out


@functools.lru_cache(maxsize=4)
def _plain_background(h: int, w: int, colour: tuple[int, ...]) -> NDArray[np.uint8]:
    out = np.asarray(cv2.merge([np.full((h, w), c, dtype=np.uint8) for c in colour]), dtype=np.uint8)
    out.setflags(write=False)
    return out


MAX_BLUR = 50.0
"""The largest blur a rendered frame takes [px]: the marker's circles are about 35 px wide at 0.5 m,
so a blur beyond this leaves nothing to see, and OpenCV's cost grows with the kernel (35 s at 1000)."""


def check_blur(value: float) -> float:
    """A blur's standard deviation [px], in ``[0, MAX_BLUR]``.

    Parameters
    ----------
    value
        The standard deviation [px].

    Returns
    -------
    float
        ``value`` as a float.

    Raises
    ------
    RangeError
        If it is negative or above `MAX_BLUR`.
    NonFiniteError, ShapeError
        If it is NaN, inf or not a number.
    """
    sigma = real(value, "blur_sigma", units="px", least=0.0)
    if sigma > MAX_BLUR:
        raise RangeError(f"blur_sigma: expected a blur of at most {MAX_BLUR:g} px, got {sigma}")
    return sigma


def render_view(
    camera: Camera,
    camera_pose: ArrayLike,
    marker_pose: ArrayLike,
    *,
    background: Background = (128, 128, 128),
    blur_sigma: float = 0.0,
    noise_std: float = 0.0,
    rng: np.random.Generator | int | None = None,
    out: NDArray[np.uint8] | None = None,
    texture: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """Render what the camera sees of the Marker1 plate (or another texture on the same plate).

    Parameters
    ----------
    camera
        The camera model, e.g. ``Camera.from_fov(50, 1024, 768)``.
    camera_pose
        ``(4, 4)`` world-from-camera, the camera's *optical* frame (x right,
        y down, z forward).
    marker_pose
        ``(4, 4)`` world-from-Marker.
    background
        A ``(B, G, R)`` colour, or a ``(height, width, 3)`` uint8 BGR image
        (copied, not modified).
    blur_sigma
        Standard deviation of a Gaussian blur applied to the whole frame [px], in
        ``[0, MAX_BLUR]``; 0 for none.
    noise_std
        Standard deviation of additive Gaussian pixel noise [grey levels];
        0 for none.
    rng
        Random generator (or seed) for the noise.
    out
        A ``(height, width, 3)`` uint8 array to render into (saves allocating a
        frame in a loop); may be the ``background`` image itself.
    texture
        A ``(250, 250, 3)`` uint8 BGR texture printed on the 0.25 m plate instead of Marker1
        (same placement: 1 px = 1 mm, on the MarkerTexture frame), e.g.
        `qpservo.vision.aruco.aruco_texture`.

    Returns
    -------
    ndarray
        ``(height, width, 3)`` uint8 BGR image (``out`` if given).  The plate's outline is
        anti-aliased; a plate seen from behind, edge-on or entirely behind the
        camera leaves the background; a plate partly behind the camera is clipped
        at 1 cm depth.

    Raises
    ------
    ShapeError
        If an argument has the wrong type or shape (a camera that is not a `Camera`, a
        background that is neither a colour nor an image of the camera's size).
    RangeError
        If the camera has no image size, ``blur_sigma`` or ``noise_std`` is negative, a
        background colour value is outside 0..255, or a seed is negative.
    NonFiniteError
        If a pose, ``blur_sigma`` or ``noise_std`` holds NaN or inf.

    Notes
    -----
    A texture point at ``X`` (Marker frame) is drawn at ``camera.project`` of
    ``X`` to within OpenCV's 1/32 px interpolation grid.  The centre of a
    rendered circle's ellipse is offset from the projection of the circle's
    3-D centre by the perspective bias (see `perspective_bias`).
    Rendering times: ``python -m benchmarks.vision`` (0.8 ms median clean, 4.5 ms with
    blur and noise at 1024×768 on the development machine).  The noise is drawn from a fixed bank of standard
    normal samples at a random offset per frame (drawing 2.4 M fresh normals
    would cost far more than a frame): every pixel of a frame has independent noise, but
    two frames' noise fields are shifted copies of one another.
    """
    camera_with_image(camera)
    Tcm = camera_from_marker(camera_pose, marker_pose)
    sigma = check_blur(blur_sigma)
    noise = real(noise_std, "noise_std", units="grey levels", least=0.0)
    bg = check_background(camera, background)
    if rng is not None and not isinstance(rng, np.random.Generator):
        whole(rng, "rng", least=0, what="a numpy Generator or a seed")
    if texture is not None and (
        not isinstance(texture, np.ndarray) or texture.dtype != np.uint8 or texture.shape != (250, 250, 3)
    ):
        raise ShapeError(
            f"texture: expected a (250, 250, 3) uint8 BGR image, got {getattr(texture, 'shape', type(texture))}"
        )
    image = _fill_background(camera, bg, out)
    _draw_plate(camera, Tcm, image, marker1_texture() if texture is None else texture)
    if sigma > 0.0:
        cv2.GaussianBlur(image, (0, 0), sigma, dst=image, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)
    if noise > 0.0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        n = image.size
        bank = _noise_bank(n)
        start = int(gen.integers(0, bank.size - n + 1))
        unit = bank[start : start + n].reshape(image.shape)
        # image + noise·unit, rounded and saturated to 0..255 by OpenCV
        cv2.add(image, unit * np.float32(noise), dst=image, dtype=cv2.CV_8U)
    return image


@functools.lru_cache(maxsize=2)
def _noise_bank(n: int) -> NDArray[np.float32]:
    """Standard normal samples shared by all frames of ``n`` values (drawing 2.4 M fresh normals a frame is slow)."""
    bank = np.random.default_rng(0x5EED).standard_normal(n + _NOISE_BANK_EXTRA, dtype=np.float32)
    bank.setflags(write=False)
    return bank


def _draw_plate(camera: Camera, Tcm: FloatArray, out: NDArray[np.uint8], texture: NDArray[np.uint8]) -> None:
    """Composite the textured face onto ``out`` in place."""
    R = Tcm[:3, :3]
    normal = R[:, 2]
    face_centre = Tcm[:3, 3] + MARKER1_TEXTURE_OFFSET * normal
    if float(normal @ face_centre) >= -1e-12:
        return  # seen from behind or edge-on: the printed face is not visible
    corners = marker1_plate_corners() @ R.T + Tcm[:3, 3]
    clipped = not (corners[:, 2] >= _NEAR).all()
    if clipped:
        corners = _clip_near(corners, _NEAR)
        if corners.shape[0] < 3:
            return
    uv = camera.project(corners)[0]
    h, w = out.shape[:2]
    x0 = max(math.floor(uv[:, 0].min()) - 1, 0)
    y0 = max(math.floor(uv[:, 1].min()) - 1, 0)
    x1 = min(math.ceil(uv[:, 0].max()) + 2, w)
    y1 = min(math.ceil(uv[:, 1].max()) + 2, h)
    if x1 <= x0 or y1 <= y0:
        return
    # image (crop) pixel -> texture pixel.  BORDER_TRANSPARENT keeps the background where the texture is
    # not sampled and, for the pixels on the plate's outline, blends the texture with the background
    # bilinearly, which puts the 50 % level exactly on the texture's outer edge (coordinates -0.5, 249.5).
    H = _homography(camera, Tcm)
    shift = np.array([[1.0, 0.0, float(x0)], [0.0, 1.0, float(y0)], [0.0, 0.0, 1.0]])
    M = np.linalg.inv(H) @ shift
    crop = out[y0:y1, x0:x1]
    target = crop.copy() if clipped else crop
    warped = cv2.warpPerspective(
        texture,
        M,
        (x1 - x0, y1 - y0),
        dst=target,
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_TRANSPARENT,
    )
    if clipped:
        poly = np.zeros(crop.shape[:2], dtype=np.uint8)
        pts = np.round((uv - (x0, y0)) * 16.0).astype(np.int32)
        cv2.fillConvexPoly(poly, pts, 255, lineType=cv2.LINE_8, shift=4)
        cv2.copyTo(warped, poly, crop)
    elif not np.shares_memory(warped, out):  # OpenCV allocated a new array after all
        crop[:] = warped
