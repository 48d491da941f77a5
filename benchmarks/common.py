"""Shared pieces of the benchmarks: controller names, environment header (public API only)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import qpservo
from qpservo import Camera, Robot, pa10, pa10_camera
from qpservo.solvers import QP, DampedLeastSquares, PseudoInverse, StepSolver, available_backends

#: Damping of the ``dls`` controller [px/rad].
DLS_DAMPING = 10.0

BASELINE = "pinv-scale"


@lru_cache(maxsize=1)
def pa10_models() -> tuple[Robot, Camera]:
    """The built-in PA10 and its camera, built once per (worker) process."""
    return pa10(), pa10_camera()


def controller_names() -> list[str]:
    """Every controller the benchmarks know on this machine: baselines, then ``qp-<backend>``."""
    names = ["pinv-scale", "pinv-clip", "dls"]
    names += [f"qp-{b}" for b in available_backends() if not b.startswith("qpsolvers:")]
    return names


def make_controller(name: str) -> StepSolver:
    """A fresh step solver for a controller name (``pinv-scale``, ``pinv-clip``, ``dls``, ``qp-<backend>``)."""
    if name == "pinv-scale":
        return PseudoInverse("scale")
    if name == "pinv-clip":
        return PseudoInverse("clip")
    if name == "pinv-none":
        return PseudoInverse("none")
    if name == "dls":
        return DampedLeastSquares(DLS_DAMPING)
    if name.startswith("qp-"):
        return QP(name[3:])
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(controller_names())}")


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
