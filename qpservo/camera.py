"""Pinhole camera: projection, visibility and the point-feature interaction matrix.

Points are given in the camera's optical frame: x right, y down, z forward
(depth), in metres.  Pixels are ``(u, v)`` with ``(0, 0)`` the centre of the
top-left pixel, u to the right and v down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array
from .errors import DepthError, RangeError, ShapeError

__all__ = ["Camera"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera without distortion.

    Parameters
    ----------
    fx, fy
        Focal lengths [px].
    cx, cy
        Principal point [px].
    width, height
        Image size [px].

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
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            value = as_finite_float(getattr(self, name), name, units="px")
            if value <= 0.0:
                raise RangeError(f"{name}: expected a focal length > 0 px, got {value}")
        for name in ("cx", "cy"):
            as_finite_float(getattr(self, name), name, units="px")
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise ShapeError(f"{name}: expected a positive whole number of pixels, got {value!r}")
            object.__setattr__(self, name, int(value))

    @classmethod
    def from_fov(cls, fov_y_deg: float, width: int, height: int) -> Camera:
        """Camera with square pixels from its vertical field of view.

        Parameters
        ----------
        fov_y_deg
            Vertical field of view [deg], in (0, 180).
        width, height
            Image size [px].  The principal point is the image centre
            ``(width / 2, height / 2)``, as in RobWork's simulated camera.
        """
        fov = as_finite_float(fov_y_deg, "fov_y_deg", units="deg")
        if not 0.0 < fov < 180.0:
            raise RangeError(f"fov_y_deg: expected a field of view in (0, 180) deg, got {fov}")
        f = (height / 2.0) / math.tan(math.radians(fov) / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)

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
        pixels
            ``(N, 2)`` array [px].
        depths
            ``(N,)`` array [m], the z coordinates.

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
        ``(N,)`` bool array.
        """
        uv = as_float_array(pixels, "pixels", (None, 2), units="[px]", finite=False)
        lo = -0.5 + margin
        return (
            np.isfinite(uv).all(axis=1)
            & (uv[:, 0] >= lo)
            & (uv[:, 0] <= self.width - 0.5 - margin)
            & (uv[:, 1] >= lo)
            & (uv[:, 1] <= self.height - 0.5 - margin)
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
            Smallest depth that counts as in front [m].

        Returns
        -------
        ``(N,)`` bool array.
        """
        p = as_float_array(points, "points", (None, 3), units="[m]")
        z = p[:, 2]
        front = z > min_depth
        safe_z = np.where(front, z, 1.0)
        uv = np.column_stack((self.cx + self.fx * p[:, 0] / safe_z, self.cy + self.fy * p[:, 1] / safe_z))
        return front & self.in_image(uv, margin=margin)

    def interaction_matrix(self, pixels: ArrayLike, depths: ArrayLike | float) -> FloatArray:
        """Point-feature interaction matrix in pixel units.

        For a point fixed in the world and a camera moving with twist
        ``(v, ω)`` expressed in its own optical frame, the pixel velocity is
        ``d(u, v)/dt = L · (v, ω)``.

        Parameters
        ----------
        pixels
            ``(N, 2)`` array [px].
        depths
            ``(N,)`` array or a single number [m], each > 0.

        Returns
        -------
        ``(2N, 6)`` array; the first three columns in [px/m], the last three
        in [px/rad].  Rows alternate u, v for each point.
        """
        uv = as_float_array(pixels, "pixels", (None, 2), units="[px]")
        n = uv.shape[0]
        z = np.asarray(depths, dtype=np.float64)
        if z.ndim == 0:
            z = np.full(n, float(z))
        elif z.shape != (n,):
            raise ShapeError(f"depths: expected a number or shape ({n},) [m], got {z.shape}")
        if not np.isfinite(z).all():
            raise DepthError(f"depths: expected finite depths > 0 m, got {z.tolist()}")
        if (z <= 0.0).any():
            raise DepthError(f"depths: expected depths > 0 m (points in front of the camera), got {z.tolist()}")
        return _interaction(self.fx, self.fy, self.cx, self.cy, uv, z)


def _interaction(fx: float, fy: float, cx: float, cy: float, uv: FloatArray, z: FloatArray) -> FloatArray:
    """Unchecked interaction matrix; ``uv`` (N, 2) [px], ``z`` (N,) [m].

    For the few points of a servo task, a loop over Python floats is several times faster than
    vectorised numpy (whose per-call overhead dominates at this size); many points go vectorised.
    """
    n = uv.shape[0]
    if n > 16:
        return _interaction_vectorized(fx, fy, cx, cy, uv, z)
    rows: list[tuple[float, ...]] = []
    for (u, v), zi in zip(uv.tolist(), z.tolist(), strict=True):
        x = (u - cx) / fx
        y = (v - cy) / fy
        iz = 1.0 / zi
        rows.append((-fx * iz, 0.0, fx * x * iz, fx * x * y, -fx * (1.0 + x * x), fx * y))
        rows.append((0.0, -fy * iz, fy * y * iz, fy * (1.0 + y * y), -fy * x * y, -fy * x))
    return np.array(rows)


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
