"""Argument checks shared by the public functions (not part of the public API)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import NonFiniteError, RangeError, ShapeError

FloatArray = NDArray[np.float64]


def _shape_text(shape: Sequence[int | str | None], names: Sequence[str] | None = None) -> str:
    parts = list(names) if names is not None else ["N" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def as_float_array(
    value: ArrayLike,
    name: str,
    shape: Sequence[int | None],
    *,
    units: str = "",
    finite: bool = True,
    names: Sequence[str] | None = None,
) -> FloatArray:
    """Return ``value`` as a float64 array of the given shape, or raise a named error.

    ``None`` in ``shape`` accepts any length along that axis; ``names`` describes the axes in messages
    (``("2N", "n")``), by default ``N`` for any length.
    """
    try:
        complex_value = np.iscomplexobj(value)  # it converts too: a ragged list fails here
    except (TypeError, ValueError):
        complex_value = False
    if complex_value:
        raise ShapeError(f"{name}: expected real numbers{' ' + units if units else ''}, got a complex value {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        unit_text = f" {units}" if units else ""
        raise ShapeError(
            f"{name}: expected a numeric array of shape {_shape_text(shape, names)}{unit_text}, got {value!r}"
        ) from exc
    ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape, strict=False))
    if not ok:
        unit_text = f" {units}" if units else ""
        raise ShapeError(f"{name}: expected shape {_shape_text(shape, names)}{unit_text}, got {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise NonFiniteError(f"{name}: expected finite values, got NaN or inf in {np.array2string(arr, threshold=12)}")
    return arr


def as_finite_float(value: float, name: str, *, units: str = "") -> float:
    """Return ``value`` as a finite float, or raise a named error (a bool or a string is not a number:
    ``True`` would read as 1 and ``"0.1"`` as 0.1)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ShapeError(f"{name}: expected a number{' in ' + units if units else ''}, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected a number{' in ' + units if units else ''}, got {value!r}") from exc
    except OverflowError as exc:  # an int beyond float range (10**400)
        raise NonFiniteError(
            f"{name}: expected a finite number{' in ' + units if units else ''}, got one beyond float range"
        ) from exc
    if not np.isfinite(out):
        raise NonFiniteError(f"{name}: expected a finite number{' in ' + units if units else ''}, got {out}")
    return out


def vector_fast(value: ArrayLike, name: str, n: int, *, units: str = "") -> FloatArray:
    """`as_float_array` for an ``(n,)`` vector, with a sub-microsecond path for the hot loop.

    A float64 ndarray of the right shape whose squared norm is finite is returned as is (NaN and
    inf propagate into the norm); anything else goes through the full check.
    """
    if (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.shape == (n,)
        and math.isfinite(float(value @ value))
    ):
        return value
    return as_float_array(value, name, (n,), units=units)


def matrix_fast(
    value: ArrayLike,
    name: str,
    rows: int | None,
    cols: int | None,
    *,
    units: str = "",
    names: Sequence[str] | None = None,
) -> FloatArray:
    """`as_float_array` for a 2-D array, with a fast path like `vector_fast`."""
    if (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.ndim == 2
        and (rows is None or value.shape[0] == rows)
        and (cols is None or value.shape[1] == cols)
        and math.isfinite(float(np.add.reduce(value, axis=None)))
    ):
        return value
    return as_float_array(value, name, (rows, cols), units=units, names=names)


def positive_float(value: float, name: str, *, what: str, units: str = "") -> float:
    """Return ``value`` as a finite float > 0, or raise `RangeError` naming it (``what`` describes it)."""
    out = as_finite_float(value, name, units=units)
    if out <= 0.0:
        unit_text = f" {units}" if units else ""
        raise RangeError(f"{name}: expected {what} > 0{unit_text}, got {out}")
    return out


def flag(value: object, name: str) -> bool:
    """``value`` as a bool (True, False or a numpy bool), or `ShapeError` naming it (``"no"`` or 1
    are not flags: a truthy string would silently switch a setting on)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ShapeError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


class Switch:
    """An on/off setting of a class, assignable and checked: a data descriptor that keeps the value
    in the instance's ``_NAME`` and takes only bools (`flag`), in ``__init__`` as later.

    Parameters
    ----------
    doc
        What the setting does (the attribute's docstring).
    """

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc
        self._name = self._attr = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self._name = name
        self._attr = "_" + name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> Switch: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> bool: ...

    def __get__(self, obj: object | None, owner: type | None = None) -> bool | Switch:
        if obj is None:
            return self
        value: bool = obj.__dict__[self._attr]
        return value

    def __set__(self, obj: object, value: object) -> None:
        obj.__dict__[self._attr] = flag(value, self._name)


def fixed_attribute(name: str, owner: object, role: str, why: str = "") -> AttributeError:
    """The error for assigning an attribute that is fixed once its owner is built.

    Parameters
    ----------
    name
        The attribute.
    owner
        The object it belongs to (its type names what to build instead).
    role
        What the owner is, in words ("servo", "robot", "solver", ...).
    why
        Why it is fixed (what reads it when the owner is built), or "".

    Returns
    -------
    AttributeError
        ``"{name}: fixed when the {role} is built ({why}); build a new {type}"``.
    """
    reason = f" ({why})" if why else ""
    return AttributeError(f"{name}: fixed when the {role} is built{reason}; build a new {type(owner).__name__}")


class FixedSettings:
    """Mixin: the attributes named in ``_settings`` are set once, in ``__init__``, where they are
    checked; assigning one afterwards raises `AttributeError` (build a new object instead). Other
    attributes (caches, state) are untouched."""

    _settings: ClassVar[tuple[str, ...]] = ()

    def __setattr__(self, name: str, value: Any) -> None:
        if name in self._settings and name in self.__dict__:
            raise fixed_attribute(name, self, type(self).__name__, "it is checked then")
        object.__setattr__(self, name, value)
