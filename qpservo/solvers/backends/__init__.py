"""QP backends: one module per solver, behind one small interface.

Direct backends keep a persistent solver workspace, set up once and then updated and warm-started
each step: ``"daqp"`` (dual active set), ``"proxqp"`` (ProxSuite's dense ProxQP with box
constraints), ``"osqp"`` (OSQP, ADMM). Any other solver that ``qpsolvers`` has installed is reached
by its qpsolvers name (``"clarabel"``, ``"quadprog"``, ...) or, for any solver, by
``"qpsolvers:NAME"`` (one-shot calls through qpsolvers, no persistent workspace). Each shares the
`Backend` base: infinite bounds translated, exceptions caught, answers validated, the workspace reset
after a failure. A backend of your own implements the `QPBackend` protocol (or subclasses `Backend`)
and is passed to ``QP(backend=...)`` as an instance.
"""

from __future__ import annotations

from collections.abc import Callable

from ...errors import UnknownBackendError
from .base import Backend, BackendResult, QPBackend

__all__ = ["Backend", "BackendResult", "QPBackend", "available_backends", "backend_of", "make_backend"]


def _daqp(tolerance: float) -> QPBackend:
    from .daqp import DaqpBackend

    return DaqpBackend(tolerance=tolerance)


def _proxqp(tolerance: float) -> QPBackend:
    from .proxqp import ProxqpBackend

    return ProxqpBackend(tolerance=tolerance)


def _osqp(tolerance: float) -> QPBackend:
    from .osqp import OsqpBackend

    return OsqpBackend(tolerance=tolerance)


_DIRECT: dict[str, tuple[str, Callable[[float], QPBackend]]] = {
    "daqp": ("daqp", _daqp),
    "proxqp": ("proxsuite", _proxqp),
    "osqp": ("osqp", _osqp),
}


def _qpsolvers_names() -> list[str]:
    try:
        import qpsolvers
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        return []
    return sorted(qpsolvers.available_solvers)


def _importable(module: str) -> bool:
    from importlib.util import find_spec

    return find_spec(module) is not None


def available_backends() -> list[str]:
    """Names accepted by ``QP(backend=...)`` on this machine.

    Returns
    -------
    list of str
        Direct backends first, then qpsolvers names, then ``"qpsolvers:NAME"`` for each.
    """
    names = [name for name, (module, _) in _DIRECT.items() if _importable(module)]
    names += [s for s in _qpsolvers_names() if s not in names]
    names += [f"qpsolvers:{s}" for s in _qpsolvers_names()]
    return names


def make_backend(name: str, *, tolerance: float) -> QPBackend:
    """Create the backend called ``name``.

    Parameters
    ----------
    name
        A name from `available_backends` (case and surrounding spaces ignored).
    tolerance
        The backend's tolerance, in its own sense.

    Returns
    -------
    QPBackend
        A fresh backend with no workspace yet.

    Raises
    ------
    UnknownBackendError
        If ``name`` is not known or its package is not installed; the message lists what is.
    """
    if not isinstance(name, str):
        raise UnknownBackendError(f"backend: expected a backend name (str) or a QPBackend, got {name!r}")
    key = name.strip().lower()
    if key in _DIRECT and _importable(_DIRECT[key][0]):
        return _DIRECT[key][1](tolerance)
    solver = key.split(":", 1)[1] if key.startswith("qpsolvers:") else key
    if solver in _qpsolvers_names():
        from .generic import QpsolversBackend

        return QpsolversBackend(solver, tolerance=tolerance)
    raise UnknownBackendError(
        f"backend: unknown QP backend {name!r}; available here: {', '.join(available_backends())}"
    )


def backend_of(backend: object, *, tolerance: float) -> tuple[QPBackend, str]:
    """A solver's backend from what a user gave: a name (`make_backend`) or a `QPBackend`.

    Parameters
    ----------
    backend
        A backend name, or an object with ``solve()`` and ``reset()``.
    tolerance
        The tolerance of a backend made from a name.

    Returns
    -------
    backend, name
        The backend, and its name (lower-case for a name; the instance's ``name`` or its type's).

    Raises
    ------
    UnknownBackendError
        If ``backend`` is neither.
    """
    if isinstance(backend, str):
        return make_backend(backend, tolerance=tolerance), backend.strip().lower()
    if callable(getattr(backend, "solve", None)) and callable(getattr(backend, "reset", None)):
        return backend, str(getattr(backend, "name", type(backend).__name__))  # type: ignore[return-value]
    raise UnknownBackendError(
        f"backend: expected a backend name (str) or a QPBackend with solve() and reset(), got {backend!r}"
    )
