"""The record of one servo run, its summary figures, and CSV / NumPy exports."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field, fields
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import FloatArray

__all__ = ["LIMIT_TOL", "SUMMARY_KEYS", "Trace"]

LIMIT_TOL = 1e-9
"""Tolerance of the limit-violation counts [rad] and [rad/s]."""

SUMMARY_KEYS = (
    "steps",
    "max_error_px",
    "rms_error_px",
    "max_error_after_start_px",
    "velocity_violations",
    "position_violations",
    "lost_steps",
    "solve_time_median_us",
    "solve_time_p99_us",
    "fallbacks",
)
"""Keys of `Trace.summary`, in order."""


@dataclass(frozen=True)
class Trace:
    """One servo run, step by step (K steps, n joints, N points).

    Step k: the marker moves to pose k, the camera measures (``errors[k]`` is measured then, before
    the correction), the solver chooses ``dq[k]``, and the robot ends the step at ``q[k]``.

    Attributes
    ----------
    t
        ``(K,)`` time at the start of each step, ``k · dt`` [s].
    q
        ``(K, n)`` configuration after each step [rad]; ``q0`` is the start.
    dq
        ``(K, n)`` joint steps [rad].
    joint_velocity
        ``(K, n)`` ``dq / (dt − tau_k)`` [rad/s].
    tool_pose
        ``(K, 6)`` tool x, y, z [m] and RobWork roll, pitch, yaw [rad] after each step.
    errors
        ``(K, N)`` Euclidean pixel error of each point [px] (NaN where the point was lost).
    pixels
        ``(K, N, 2)`` measured pixels [px] (NaN where lost).
    target
        ``(N, 2)`` target pixels [px].
    tau
        ``(K,)`` compute time of each step [s] (modelled or measured).
    solve_time
        ``(K,)`` solver time [s] (0 on lost steps).
    status
        ``(K,)`` step status text (``optimal``, ``saturated``, ``fallback``, ``lost``, ...).
    active_bounds
        ``(K,)`` joints on a bound.
    lost
        ``(K,)`` bool: a point was outside the image or behind the camera (the robot held still).
    q0
        ``(n,)`` start configuration [rad].
    v_max, q_min, q_max
        ``(n,)`` the limits the run was checked against.
    dt
        Control period [s].
    params
        The run's parameters (solver, tau, depth, gain, ...), for records.
    """

    t: FloatArray
    q: FloatArray
    dq: FloatArray
    joint_velocity: FloatArray
    tool_pose: FloatArray
    errors: FloatArray
    pixels: FloatArray
    target: FloatArray
    tau: FloatArray
    solve_time: FloatArray
    status: np.ndarray
    active_bounds: np.ndarray
    lost: np.ndarray
    q0: FloatArray
    v_max: FloatArray
    q_min: FloatArray
    q_max: FloatArray
    dt: float
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of steps K."""
        return int(self.t.shape[0])

    @property
    def step_error(self) -> FloatArray:
        """``(K,)`` e_k: the largest Euclidean pixel error over the points at step k [px] (NaN if lost)."""
        e = self.errors
        out = np.full(e.shape[0], np.nan)
        ok = ~np.isnan(e).all(axis=1)
        out[ok] = np.nanmax(e[ok], axis=1)
        return out

    @property
    def held(self) -> np.ndarray:
        """``(K,)`` bool: the robot held still (marker lost, or the step's time overran ``dt``)."""
        return np.asarray(self.lost | (self.status == "overrun"))

    @property
    def velocity_violation(self) -> np.ndarray:
        """``(K,)`` bool: some joint moved faster than its limit, ``|dq_i| > v_max,i (dt − tau_k) + 1e-9``.

        Steps where the robot held still (`held`) do not count.
        """
        span = np.maximum(self.dt - self.tau, 0.0)[:, None]
        moved = ~self.held
        return np.asarray(moved & (np.abs(self.dq) > self.v_max * span + LIMIT_TOL).any(axis=1))

    @property
    def position_violation(self) -> np.ndarray:
        """``(K,)`` bool: after the step some joint is outside its position limits (by more than 1e-9 rad)."""
        return np.asarray(((self.q < self.q_min - LIMIT_TOL) | (self.q > self.q_max + LIMIT_TOL)).any(axis=1))

    def summary(self) -> dict[str, Any]:
        """Per-run figures (the keys of `SUMMARY_KEYS`).

        ``max_error_px`` and ``rms_error_px`` are the max and RMS over steps of e_k (lost steps left
        out); ``max_error_after_start_px`` the max excluding step 0, whose error is the marker's
        jump from its starting pose to the sequence's first line; violation counts are numbers of
        steps; solve times in µs over the steps that were solved.
        """
        e = self.step_error
        ok = ~np.isnan(e)
        st = self.solve_time[~self.held] * 1e6
        after = e[1:][ok[1:]]
        return {
            "steps": self.steps,
            "max_error_px": float(e[ok].max()) if ok.any() else float("nan"),
            "rms_error_px": float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else float("nan"),
            "max_error_after_start_px": float(after.max()) if after.size else float("nan"),
            "velocity_violations": int(self.velocity_violation.sum()),
            "position_violations": int(self.position_violation.sum()),
            "lost_steps": int(self.lost.sum()),
            "solve_time_median_us": float(np.median(st)) if st.size else float("nan"),
            "solve_time_p99_us": float(np.percentile(st, 99)) if st.size else float("nan"),
            "fallbacks": int(np.count_nonzero(self.status == "fallback")),
        }

    def to_npz(self, path: str | PathLike[str]) -> None:
        """Save every array (and ``dt``, ``params`` as JSON) to a NumPy ``.npz`` file."""
        import json

        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("dt", "params")}
        arrays["status"] = self.status.astype(str)
        np.savez(Path(path), dt=np.array(self.dt), params=np.array(json.dumps(self.params, default=str)), **arrays)

    @classmethod
    def from_npz(cls, path: str | PathLike[str]) -> Trace:
        """Load a trace written by `to_npz`."""
        import json

        with np.load(Path(path), allow_pickle=False) as data:
            kwargs: dict[str, Any] = {k: data[k] for k in data.files if k not in ("dt", "params")}
            kwargs["dt"] = float(data["dt"])
            kwargs["params"] = json.loads(str(data["params"]))
        return cls(**kwargs)

    def to_csv(self, path: str | PathLike[str]) -> None:
        """Write one row a step, one column a quantity, with units in the header."""
        n = self.q.shape[1]
        npts = self.errors.shape[1]
        header = ["step", "t [s]"]
        header += [f"q{i + 1} [rad]" for i in range(n)]
        header += [f"dq{i + 1} [rad]" for i in range(n)]
        header += [f"qd{i + 1} [rad/s]" for i in range(n)]
        header += ["tool_x [m]", "tool_y [m]", "tool_z [m]", "tool_roll [rad]", "tool_pitch [rad]", "tool_yaw [rad]"]
        for j in range(npts):
            header += [f"u{j + 1} [px]", f"v{j + 1} [px]", f"error{j + 1} [px]"]
        header += ["step_error [px]", "tau [s]", "solve_time [us]", "status", "active_bounds", "lost"]
        header += ["velocity_violation", "position_violation"]
        e = self.step_error
        vv, pv = self.velocity_violation, self.position_violation
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for k in range(self.steps):
                row: list[Any] = [k, repr(float(self.t[k]))]
                row += [repr(float(v)) for v in self.q[k]]
                row += [repr(float(v)) for v in self.dq[k]]
                row += [repr(float(v)) for v in self.joint_velocity[k]]
                row += [repr(float(v)) for v in self.tool_pose[k]]
                for j in range(npts):
                    row += [repr(float(self.pixels[k, j, 0])), repr(float(self.pixels[k, j, 1]))]
                    row += [repr(float(self.errors[k, j]))]
                row += [repr(float(e[k])), repr(float(self.tau[k])), repr(float(self.solve_time[k] * 1e6))]
                row += [str(self.status[k]), int(self.active_bounds[k]), int(bool(self.lost[k]))]
                row += [int(bool(vv[k])), int(bool(pv[k]))]
                w.writerow(row)
