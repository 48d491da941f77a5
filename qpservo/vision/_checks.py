"""Argument checks of the vision functions (not part of the public API).

The project's rule: a wrong type or shape raises `ShapeError`, a value out of range or an unknown
choice `RangeError`, NaN or inf `NonFiniteError`; each message names the argument.
"""

from __future__ import annotations

import numbers
import operator

import numpy as np

from .._validation import as_finite_float, flag
from ..camera import Camera
from ..errors import RangeError, ShapeError

__all__ = ["camera_with_image", "flag", "real", "whole"]


def real(
    value: object,
    name: str,
    *,
    units: str = "",
    least: float | None = None,
    above: float | None = None,
    most: float | None = None,
) -> float:
    """``value`` as a finite float, or a named error.

    Parameters
    ----------
    value
        A real number (not a bool, not a string).
    name
        The argument's name, for the message.
    units
        Its units, for the message (``"px"``).
    least, above, most
        Bounds: ``value >= least``, ``value > above``, ``value <= most``.

    Returns
    -------
    float

    Raises
    ------
    ShapeError
        If ``value`` is not a real number.
    NonFiniteError
        If it is NaN or inf.
    RangeError
        If it is outside the bounds.
    """
    unit_text = f" {units}" if units else ""
    is_array_scalar = isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"
    if isinstance(value, (bool, np.bool_)) or not (isinstance(value, numbers.Real) or is_array_scalar):
        raise ShapeError(f"{name}: expected a real number{unit_text}, got {value!r}")
    out = as_finite_float(value, name, units=units)  # type: ignore[arg-type]
    if least is not None and out < least:
        raise RangeError(f"{name}: expected a value >= {least:g}{unit_text}, got {out:g}")
    if above is not None and out <= above:
        raise RangeError(f"{name}: expected a value > {above:g}{unit_text}, got {out:g}")
    if most is not None and out > most:
        raise RangeError(f"{name}: expected a value <= {most:g}{unit_text}, got {out:g}")
    return out


def whole(value: object, name: str, *, least: int | None = None, most: int | None = None, what: str = "") -> int:
    """``value`` as an int (a Python or numpy integer, not a bool or a float), or a named error.

    Raises
    ------
    ShapeError
        If ``value`` is not a whole number.
    RangeError
        If it is below ``least`` or above ``most``.
    """
    what_text = f" ({what})" if what else ""
    if isinstance(value, (bool, np.bool_)):
        raise ShapeError(f"{name}: expected a whole number{what_text}, got {value!r}")
    try:
        out = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ShapeError(f"{name}: expected a whole number{what_text}, got {value!r}") from None
    if (least is not None and out < least) or (most is not None and out > most):
        lo = "" if least is None else f">= {least}"
        hi = "" if most is None else f"<= {most}"
        raise RangeError(f"{name}: expected a whole number {' and '.join(t for t in (lo, hi) if t)}, got {out}")
    return int(out)


def camera_with_image(camera: object, name: str = "camera", *, image: bool = True) -> Camera:
    """``camera`` if it is a `Camera` (with an image size when ``image``), else a named error.

    Raises
    ------
    ShapeError
        If it is not a `qpservo.camera.Camera`.
    RangeError
        If ``image`` and the camera has no image size (a normalised camera).
    """
    if not isinstance(camera, Camera):
        raise ShapeError(f"{name}: expected a qpservo.Camera, got {type(camera).__name__}")
    if image and (camera.width is None or camera.height is None):
        raise RangeError(f"{name}: expected a camera with an image size (width, height) to render; got {camera}")
    return camera
