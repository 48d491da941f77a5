"""Shared pieces of the benchmarks: the controllers they know, and the environment header (public API only).

A *controller* is a step solver together with the limits and terms its servo enforces: the 2016
baseline is ``PseudoInverse("scale")`` with the velocity and position box; ``qp-daqp-acc`` is
``QP("daqp")`` with velocity, braking position and acceleration limits; and so on (`CONTROLLERS`).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import qpservo
from qpservo import Camera, Robot, pa10, pa10_camera
from qpservo.estimation import ConstantVelocityKalman, TargetMotionEstimate
from qpservo.limits import AccelerationLimit, FieldOfView, JointDamper, Limit, PositionLimit, VelocityLimit
from qpservo.solvers import QP, DampedLeastSquares, Predictive, PseudoInverse, StepSolver, available_backends
from qpservo.task import Depth
from qpservo.terms import Term

#: Damping of the ``dls`` controllers [px/rad].
DLS_DAMPING = 10.0
#: Margin of the field-of-view rows of the ``*-fov`` controllers [px].
FOV_MARGIN = 10.0

BASELINE = "pinv-scale"
ACCELERATION_BASELINE = "pinv-scale-acc"

#: The 2016 limits: velocity and position.
VELOCITY_LIMITS: tuple[Limit, ...] = (VelocityLimit(), PositionLimit())


def acceleration_limits() -> tuple[Limit, ...]:
    """Velocity, position with braking, and acceleration limits (the workcell's real ones)."""
    return (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())


@dataclass(frozen=True)
class Controller:
    """A named controller: how to make its solver, and the limits and terms of its servo.

    Attributes
    ----------
    name
        Its name in the benchmarks (``qp-daqp-acc``).
    solver
        Makes a fresh step solver.
    limits
        The servo's limits.
    terms
        The servo's terms.
    family
        ``"velocity"`` (the 2016 limits) or ``"acceleration"``.
    help
        One line for ``--help`` and the docs.
    feedforward
        Makes a fresh target-motion estimate for the servo (``ImageServo(feedforward=...)``), or None.
    depth
        The servo's depth (``"estimated"``, say), or None for the benchmark's own ``--depth``.
    """

    name: str
    solver: Callable[[], StepSolver]
    limits: tuple[Limit, ...] = VELOCITY_LIMITS
    terms: tuple[Term, ...] = ()
    family: str = "velocity"
    help: str = ""
    feedforward: Callable[[], TargetMotionEstimate] | None = None
    depth: Depth | None = None

    def servo_options(self, depth: Depth) -> dict[str, Any]:
        """Keyword arguments of `qpservo.simulate` (and `qpservo.ImageServo`) for this controller.

        Parameters
        ----------
        depth
            The run's depth, used unless the controller has its own.

        Returns
        -------
        dict
            ``limits``, ``terms``, ``depth`` and ``feedforward`` (a fresh estimate, or None).
        """
        return {
            "limits": self.limits,
            "terms": self.terms,
            "depth": depth if self.depth is None else self.depth,
            "feedforward": None if self.feedforward is None else self.feedforward(),
        }


def _qp(backend: str) -> Callable[[], StepSolver]:
    return lambda: QP(backend)


def _direct_backends() -> list[str]:
    return [b for b in available_backends() if not b.startswith("qpsolvers:")]


def controllers() -> dict[str, Controller]:
    """Every controller the benchmarks know on this machine, by name."""
    out: dict[str, Controller] = {}

    def add(c: Controller) -> None:
        out[c.name] = c

    add(
        Controller(
            "pinv-scale",
            lambda: PseudoInverse("scale"),
            help="the baseline: least-norm step scaled as a whole into the velocity box (keeps its direction)",
        )
    )
    add(
        Controller(
            "pinv-clip",
            lambda: PseudoInverse("clip"),
            help="least-norm step clipped joint by joint to the velocity box (the 2016 code's saturation)",
        )
    )
    add(
        Controller(
            "dls",
            lambda: DampedLeastSquares(DLS_DAMPING),
            help=f"damped least squares (λ = {DLS_DAMPING:g} px/rad), scaled",
        )
    )
    add(
        Controller(
            "pinv-none", lambda: PseudoInverse("none"), help="the unsaturated least-norm step (ignores every limit)"
        )
    )
    add(
        Controller(
            "pinv-2016",
            lambda: PseudoInverse("clip", truncation=1e-6),
            family="2016",
            help="the 2016 code's step: RobWork's truncated pseudo-inverse of Z Zᵀ (precision 1e-6), clipped per joint",
        )
    )
    for b in _direct_backends():
        add(Controller(f"qp-{b}", _qp(b), help=f"qpservo's QP on {b}, velocity and position limits"))
    add(
        Controller(
            "qp-daqp-ff",
            _qp("daqp"),
            help="qp-daqp cancelling the target's predicted image motion (constant-velocity Kalman filter)",
            feedforward=ConstantVelocityKalman,
        )
    )
    add(
        Controller(
            "qp-daqp-depth",
            _qp("daqp"),
            help='qp-daqp with each point\'s depth estimated online (depth="estimated", from 0.5 m)',
            depth="estimated",
        )
    )
    add(
        Controller(
            "pinv-scale-acc",
            lambda: PseudoInverse("scale", acceleration=True),
            acceleration_limits(),
            family="acceleration",
            help="the 2016 step, its velocity change scaled into the velocity and acceleration boxes",
        )
    )
    for b in _direct_backends():
        if b not in ("daqp", "proxqp", "osqp"):
            continue
        add(
            Controller(
                f"qp-{b}-acc",
                _qp(b),
                acceleration_limits(),
                family="acceleration",
                help=f"QP on {b}: velocity, position with braking, acceleration",
            )
        )
        add(
            Controller(
                f"qp-{b}-acc-fov",
                _qp(b),
                (*acceleration_limits(), FieldOfView(margin=FOV_MARGIN, braking=True)),
                family="acceleration",
                help=f"qp-{b}-acc plus the field of view ({FOV_MARGIN:g} px margin, soft)",
            )
        )
        add(
            Controller(
                f"qp-{b}-acc-damp",
                _qp(b),
                (*acceleration_limits(), JointDamper()),
                family="acceleration",
                help=f"qp-{b}-acc plus joint-limit dampers",
            )
        )
    add(
        Controller(
            "qp-daqp-acc-ff",
            _qp("daqp"),
            acceleration_limits(),
            family="acceleration",
            help="qp-daqp-acc cancelling the target's predicted image motion (constant-velocity Kalman filter)",
            feedforward=ConstantVelocityKalman,
        )
    )
    add(
        Controller(
            "mpc-daqp-acc",
            lambda: Predictive(backend="daqp"),
            acceleration_limits(),
            family="acceleration",
            help="predictive (MPC) step on daqp over the default horizon (at least 10 periods spanning at "
            "least 0.2 s), the target's motion estimated (constant-velocity Kalman filter); every stage "
            "under the acceleration limits",
            feedforward=ConstantVelocityKalman,
        )
    )
    return out


@lru_cache(maxsize=1)
def _known() -> dict[str, Controller]:
    return controllers()


def controller_names(family: str | None = None) -> list[str]:
    """Controller names: all, or those of a family (``"velocity"``, ``"acceleration"``), without ``pinv-none``."""
    return [n for n, c in _known().items() if n != "pinv-none" and (family is None or c.family == family)]


def all_controller_names() -> list[str]:
    """Every name `make_controller` accepts."""
    return list(_known())


def get_controller(name: str) -> Controller:
    """The controller called ``name``.

    Raises
    ------
    ValueError
        If the name is unknown; the message lists the known ones.
    """
    try:
        return _known()[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(_known())}") from None


def make_controller(name: str) -> StepSolver:
    """A fresh step solver for a controller name (its limits and terms: `get_controller`)."""
    return get_controller(name).solver()


@lru_cache(maxsize=1)
def pa10_models() -> tuple[Robot, Camera]:
    """The built-in PA10 and its camera, built once per (worker) process."""
    return pa10(), pa10_camera()


@lru_cache(maxsize=1)
def panda_models() -> tuple[Robot, Camera]:
    """The built-in Franka Panda and its flange camera, built once per (worker) process."""
    from qpservo.models import panda, panda_camera

    return panda(), panda_camera()


def robot_models(robot: str) -> tuple[Robot, Camera]:
    """The models of ``--robot``: ``"pa10"`` (the 2016 workcell) or ``"panda"``."""
    return panda_models() if robot == "panda" else pa10_models()


def csv_list(kind: Callable[[str], Any], allowed: Sequence[Any] | None = None) -> Callable[[str], tuple[Any, ...]]:
    """An argparse type: a comma-separated list of ``kind`` values, each among ``allowed`` if given.

    Parameters
    ----------
    kind
        Parses one item (raises `ValueError` for a bad one).
    allowed
        The values an item may take, or None for any.

    Returns
    -------
    parse : callable
        ``text -> tuple`` of the parsed items; raises `argparse.ArgumentTypeError` naming the bad ones.
    """

    def parse(text: str) -> tuple[Any, ...]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError("expected a comma-separated list")
        try:
            values = tuple(kind(t) for t in items)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
        if allowed is not None:
            bad = [v for v in values if v not in allowed]
            if bad:
                raise argparse.ArgumentTypeError(f"unknown {bad}; choose from {', '.join(map(str, allowed))}")
        return values

    return parse


def positive_seconds(text: str) -> float:
    """One item of a list of control periods: a finite number of seconds > 0 (`ValueError` if not)."""
    value = float(text)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"expected a period > 0 s, got {text}")
    return value


def whole_number(text: str) -> int:
    """An argparse type: a whole number >= 1 (steps, workers, counts).

    Parameters
    ----------
    text
        The flag's value.

    Returns
    -------
    int
        The number.

    Raises
    ------
    argparse.ArgumentTypeError
        If ``text`` is not a whole number >= 1.
    """
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=os.path.dirname(os.path.abspath(__file__)),
        )
        dirty = subprocess.run(
            # Only the code counts: regenerated results under docs/ do not make the commit "dirty".
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "qpservo", "benchmarks", "pyproject.toml"],
            capture_output=True,
            text=True,
            check=False,
            cwd=os.path.dirname(os.path.abspath(__file__)),
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def environment() -> dict[str, Any]:
    """qpservo version, git commit, Python and package versions, and the machine."""
    pkgs = {}
    for pkg in ("numpy", "pin", "qpsolvers", "daqp", "proxsuite", "osqp", "opencv-python-headless", "scipy"):
        try:
            pkgs[pkg] = version(pkg)
        except PackageNotFoundError:
            pkgs[pkg] = None
    return {
        "qpservo": qpservo.__version__,
        "commit": _git_commit(),
        "python": sys.version.split()[0],
        "packages": pkgs,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
        },
    }
