"""Pinhole camera: projection, visibility and the point-feature interaction matrix.

Points are given in the camera's optical frame: x right, y down, z forward (depth), in metres.
Pixels are ``(u, v)`` with ``(0, 0)`` the centre of the top-left pixel, u to the right and v down.
The model has no lens distortion: give qpservo undistorted pixels (for example from OpenCV's
``cv2.undistortPoints(..., P=K)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array
from .errors import DepthError, NonFiniteError, RangeError, ShapeError

__all__ = ["Camera", "point_interaction"]


def _real(value: Any, name: str, units: str) -> float:
    """A real, finite number (not a string, not a bool), or a named error."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real):
        raise ShapeError(f"{name}: expected a number [{units}], got {value!r}")
    try:
        out = float(value)
    except OverflowError:  # an int beyond float range
        out = math.inf
    if not math.isfinite(out):
        raise NonFiniteError(f"{name}: expected a finite number [{units}], got {out}")
    return out


def _pixels_count(value: Any, name: str) -> int:
    """A whole number of pixels > 0 (an int, not a bool, not a string), or a named error."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (Integral, Real)):
        raise ShapeError(f"{name}: expected a positive whole number of pixels, got {value!r}")
    try:
        f = float(value)
    except OverflowError:  # an int beyond float range
        f = math.inf
    if not math.isfinite(f) or f != int(f) or f <= 0:
        raise RangeError(f"{name}: expected a positive whole number of pixels, got {value!r}")
    return int(f)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera without distortion.

    Parameters
    ----------
    fx, fy
        Focal lengths [px], > 0.
    cx, cy
        Principal point [px].
    width, height
        Image size [px], whole numbers > 0; None for a camera without an image border (a normalised
        camera): a point is then lost only when it is behind the camera.

    Raises
    ------
    ShapeError
        If a parameter is not a number (a string, a bool).
    NonFiniteError
        If a parameter is NaN or inf.
    RangeError
        If a focal length is not > 0 or an image size is not a whole number > 0.

    Examples
    --------
    >>> cam = Camera.from_fov(50.0, 1024, 768)
    >>> round(cam.fy, 2)
    823.48
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None
    height: int | None

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            value = _real(getattr(self, name), name, "px")
            if value <= 0.0:
                raise RangeError(f"{name}: expected a focal length > 0 px, got {value}")
            object.__setattr__(self, name, value)
        for name in ("cx", "cy"):
            object.__setattr__(self, name, _real(getattr(self, name), name, "px"))
        if (self.width is None) != (self.height is None):
            raise ShapeError("width, height: expected both image sizes [px], or both None (no image border)")
        if self.width is not None:
            object.__setattr__(self, "width", _pixels_count(self.width, "width"))
            object.__setattr__(self, "height", _pixels_count(self.height, "height"))

    @classmethod
    def from_fov(cls, fov_y_deg: float, width: int, height: int) -> Camera:
        """Camera with square pixels from its vertical field of view.

        Parameters
        ----------
        fov_y_deg
            Vertical field of view [deg], in (0, 180).
        width, height
            Image size [px], whole numbers > 0. The principal point is ``(width / 2, height / 2)``,
            as in RobWork's simulated camera (the workcell's camera, whose figures qpservo
            reproduces). With pixel ``(0, 0)`` the centre of the top-left pixel, as `project` and
            `in_image` count, the image's own centre is ``((width − 1) / 2, (height − 1) / 2)``: the
            optical axis lies half a pixel right of and below it.

        Returns
        -------
        Camera
            ``fx = fy = (height / 2) / tan(fov_y / 2)`` [px], the principal point at
            ``(width / 2, height / 2)``.
        """
        fov = _real(fov_y_deg, "fov_y_deg", "deg")
        if not 0.0 < fov < 180.0:
            raise RangeError(f"fov_y_deg: expected a field of view in (0, 180) deg, got {fov}")
        w = _pixels_count(width, "width")
        h = _pixels_count(height, "height")
        f = (h / 2.0) / math.tan(math.radians(fov) / 2.0)
        return cls(fx=f, fy=f, cx=w / 2.0, cy=h / 2.0, width=w, height=h)

    @classmethod
    def normalized(cls) -> Camera:
        """The normalised camera: ``f = 1``, ``c = 0``, no image border.

        Its "pixels" are normalised image coordinates ``(x/z, y/z)``, as in ViSP's and Corke's
        examples; errors are then in those units, and no point leaves the image.

        Returns
        -------
        Camera
            ``fx = fy = 1``, ``cx = cy = 0``, ``width = height = None``.
        """
        return cls(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=None, height=None)

    @property
    def has_border(self) -> bool:
        """Whether the camera has an image size (and so points can leave the image)."""
        return self.width is not None

    @property
    def matrix(self) -> FloatArray:
        """The 3×3 intrinsic matrix K [px]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Project points given in the optical frame to pixels.

        Parameters
        ----------
        points
            ``(N, 3)`` array [m] in the optical frame.

        Returns
        -------
        pixels : ndarray
            ``(N, 2)`` ``(u, v)`` of each point [px].
        depths : ndarray
            ``(N,)`` the points' z coordinates [m].

        Raises
        ------
        DepthError
            If a point is not in front of the camera (z <= 0).
        """
        p = as_float_array(points, "points", (None, 3), units="[m]")
        z = p[:, 2]
        if (z <= 0.0).any():
            bad = np.flatnonzero(z <= 0.0)
            raise DepthError(
                "points: expected every point in front of the camera (z > 0 m); "
                f"points {bad.tolist()} have z = {z[bad].tolist()} m"
            )
        pixels = np.empty((p.shape[0], 2))
        pixels[:, 0] = self.cx + self.fx * p[:, 0] / z
        pixels[:, 1] = self.cy + self.fy * p[:, 1] / z
        return pixels, z.copy()

    def in_image(self, pixels: ArrayLike, *, margin: float = 0.0) -> np.ndarray:
        """Which pixels lie inside the image, at least ``margin`` px from its border.

        Parameters
        ----------
        pixels
            ``(N, 2)`` array [px].
        margin
            Distance from the border [px]; the image spans ``[-0.5, width - 0.5]``.

        Returns
        -------
        inside : ndarray of bool
            ``(N,)`` true where the pixel is inside (every finite pixel, for a camera without a border).
        """
        uv = as_float_array(pixels, "pixels", (None, 2), units="[px]", finite=False)
        finite = np.asarray(np.isfinite(uv).all(axis=1))
        if self.width is None or self.height is None:
            return finite
        m = as_finite_float(margin, "margin", units="px")
        lo = -0.5 + m
        return (
            finite
            & (uv[:, 0] >= lo)
            & (uv[:, 0] <= self.width - 0.5 - m)
            & (uv[:, 1] >= lo)
            & (uv[:, 1] <= self.height - 0.5 - m)
        )

    def visible(self, points: ArrayLike, *, margin: float = 0.0, min_depth: float = 1e-6) -> np.ndarray:
        """Which points are in front of the camera and project inside the image.

        Parameters
        ----------
        points
            ``(N, 3)`` array [m] in the optical frame.
        margin
            Distance from the image border [px].
        min_depth
            Smallest depth that counts as in front [m], >= 0.

        Returns
        -------
        visible : ndarray of bool
            ``(N,)`` true where the point is in front of the camera and projects inside the image.
        """
        p = as_float_array(points, "points", (None, 3), units="[m]")
        least = as_finite_float(min_depth, "min_depth", units="m")
        if least < 0.0:
            raise RangeError(f"min_depth: expected a depth >= 0 m (in front of the camera), got {least}")
        z = p[:, 2]
        front = z > least
        safe_z = np.where(front, z, 1.0)
        uv = np.column_stack((self.cx + self.fx * p[:, 0] / safe_z, self.cy + self.fy * p[:, 1] / safe_z))
        return front & self.in_image(uv, margin=margin)

    def interaction_matrix(self, pixels: ArrayLike, depths: ArrayLike | float) -> FloatArray:
        """Point-feature interaction matrix in pixel units.

        For a point fixed in the world and a camera moving with twist ``(v, ω)`` expressed in its own
        optical frame, the pixel velocity is ``d(u, v)/dt = L · (v, ω)``.

        Parameters
        ----------
        pixels
            ``(N, 2)`` array [px].
        depths
            ``(N,)`` array or a single number [m], each > 0.

        Returns
        -------
        L : ndarray
            ``(2N, 6)`` rows ``u1, v1, u2, v2, ...``; the first three columns (linear velocity) in [px/m], the
            last three (angular velocity) in [px/rad].
        """
        uv = as_float_array(pixels, "pixels", (None, 2), units="[px]")
        n = uv.shape[0]
        try:
            z = np.asarray(depths, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"depths: expected a number or shape ({n},) [m], got {depths!r}") from exc
        if z.ndim == 0:
            z = np.full(n, float(z))
        elif z.shape != (n,):
            raise ShapeError(f"depths: expected a number or shape ({n},) [m], got {z.shape}")
        if not np.isfinite(z).all():
            raise DepthError(f"depths: expected finite depths > 0 m, got {z.tolist()}")
        if (z <= 0.0).any():
            raise DepthError(f"depths: expected depths > 0 m (points in front of the camera), got {z.tolist()}")
        return point_interaction(self.fx, self.fy, self.cx, self.cy, uv, z)


def point_interaction(fx: float, fy: float, cx: float, cy: float, uv: FloatArray, z: FloatArray) -> FloatArray:
    """The interaction matrix kernel, unchecked: use `Camera.interaction_matrix` for checked arguments.

    With ``x = (u − cx)/fx`` and ``y = (v − cy)/fy``, the rows of a point are
    ``fx [−1/z, 0, x/z, x y, −(1 + x²), y]`` and ``fy [0, −1/z, y/z, 1 + y², −x y, −x]``.
    For the few points of a servo task, Python floats are several times faster than vectorised numpy
    (whose per-call overhead dominates at this size); many points go vectorised.

    Parameters
    ----------
    fx, fy, cx, cy
        Intrinsics [px].
    uv
        ``(N, 2)`` pixels [px].
    z
        ``(N,)`` depths [m], > 0.

    Returns
    -------
    L : ndarray
        ``(2N, 6)`` rows ``u1, v1, u2, v2, ...``; columns in [px/m] (linear), then [px/rad] (angular).
    """
    n = uv.shape[0]
    if n > 16:
        return _interaction_vectorized(fx, fy, cx, cy, uv, z)
    out: list[float] = []
    extend = out.extend
    for (u, v), zi in zip(uv.tolist(), z.tolist(), strict=True):
        du = u - cx  # fx · x
        dv = v - cy  # fy · y
        x = du / fx
        y = dv / fy
        iz = 1.0 / zi
        extend(
            (
                -fx * iz,
                0.0,
                du * iz,
                du * y,
                -fx - du * x,
                fx * y,
                0.0,
                -fy * iz,
                dv * iz,
                fy + dv * y,
                -dv * x,
                -fy * x,
            )
        )
    # fromiter with the length known: half the cost of np.array on a list of floats.
    L = np.fromiter(out, np.float64, 12 * n)
    L.shape = (2 * n, 6)
    return L


def _interaction_vectorized(fx: float, fy: float, cx: float, cy: float, uv: FloatArray, z: FloatArray) -> FloatArray:
    n = uv.shape[0]
    x = (uv[:, 0] - cx) / fx
    y = (uv[:, 1] - cy) / fy
    iz = 1.0 / z
    L = np.zeros((2 * n, 6))
    Lu = L[0::2]
    Lv = L[1::2]
    xy = x * y
    Lu[:, 0] = -fx * iz
    Lu[:, 2] = fx * x * iz
    Lu[:, 3] = fx * xy
    Lu[:, 4] = -fx * (1.0 + x * x)
    Lu[:, 5] = fx * y
    Lv[:, 1] = -fy * iz
    Lv[:, 2] = fy * y * iz
    Lv[:, 3] = fy * (1.0 + y * y)
    Lv[:, 4] = -fy * xy
    Lv[:, 5] = -fy * x
    return L
