"""The record of one servo run, its summary figures, and CSV / NumPy exports."""

from __future__ import annotations

import csv
from dataclasses import MISSING, dataclass, field, fields
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import FloatArray
from .errors import MissingFileError, ShapeError

__all__ = ["LIMIT_TOL", "SUMMARY_KEYS", "Trace"]

LIMIT_TOL = 1e-9
"""Tolerance of the limit-violation counts [rad] and [rad/s]; relative for accelerations."""
ROW_TOL = 1e-6
"""Tolerance of the row-violation count, in the rows' units (px for the field of view)."""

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
    "rms_error_after_start_px",
    "acceleration_violations",
    "max_acceleration_ratio",
    "deadline_misses",
    "max_slack_px",
    "row_violations",
    "max_error_after_start_with_lost_px",
    "rms_error_after_start_with_lost_px",
    "max_summed_error_px",
)
"""Keys of `Trace.summary`, in order."""


#: The fields with one row a step.
_PER_STEP = (
    "t",
    "q",
    "joint_velocity",
    "tool_pose",
    "errors",
    "pixels",
    "tau",
    "solve_time",
    "status",
    "active_bounds",
    "lost",
)


@dataclass(frozen=True)
class Trace:
    """One servo run, step by step (K steps, n joints, N points).

    Step k: the marker moves to pose k, the camera measures (``errors[k]`` is measured then, before
    the correction), the solver chooses ``dq[k]``, and the robot ends the step at ``q[k]``. On a
    step without a measurement (``lost``) the servo brakes: ``dq[k]`` is the braking step actually
    taken (zero without acceleration limits).

    Attributes
    ----------
    t
        ``(K,)`` time at the start of each step, ``k · dt`` [s].
    q
        ``(K, nq)`` configuration after each step [rad]; ``q0`` is the start.
    dq
        ``(K, n)`` joint steps [rad].
    joint_velocity
        ``(K, n)`` ``dq / (dt − tau_k)`` [rad/s], the velocity commanded (0 on an overrun step).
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
        ``(K,)`` bool: no usable measurement (a point outside the image or behind the camera, a
        missed detection, or a prediction standing in for one).
    q0
        ``(nq,)`` start configuration [rad].
    v_max
        ``(n,)`` velocity limits the run was checked against [rad/s].
    q_min, q_max
        ``(nq,)`` position limits [rad].
    dt
        Control period [s].
    params
        The run's parameters (solver, tau, depth, gain, limits, ...), for records.
    a_max
        ``(n,)`` acceleration limits [rad/s²] (``inf``: none).
    slack
        ``(K,)`` the largest slack of the soft rows at each step [px].
    iterations
        ``(K,)`` backend iterations (0 where the backend was not called).
    depths
        ``(K, N)`` the depths the interaction matrix used at each step [m] (the estimates with
        ``depth="estimated"``; NaN where the step had none).
    row_excess
        ``(K,)`` how far the step taken broke the period's inequality rows (the limits' rows, e.g.
        `qpservo.limits.FieldOfView`'s), ``max(G dq − h)`` in the rows' units (px for the field of
        view); 0 where every row held or there were none. A QP's soft rows show their slack here; the
        baselines ignore rows, and break them freely.
    lost_errors
        ``(K, N)`` on a lost step, each point's pixel error where the measurement source knew the
        point's true place (a simulation's projection outside the image) [px]; NaN elsewhere (a step
        that was seen, a point behind the camera, a source that cannot tell).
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
    a_max: FloatArray | None = None
    slack: FloatArray | None = None
    iterations: np.ndarray | None = None
    depths: FloatArray | None = None
    row_excess: FloatArray | None = None
    lost_errors: FloatArray | None = None

    def __post_init__(self) -> None:
        if np.ndim(self.dq) != 2:
            raise ShapeError(f"dq: expected (K, n) joint steps [rad], got shape {np.shape(self.dq)}")
        n, K = self.dq.shape[1], self.dq.shape[0]
        for name in _PER_STEP:
            shape = np.shape(getattr(self, name))
            if not shape or shape[0] != K:
                raise ShapeError(f"{name}: expected one row a step ({K} steps, as dq), got shape {shape}")
        if self.a_max is None:
            object.__setattr__(self, "a_max", np.full(n, np.inf))
        if self.slack is None:
            object.__setattr__(self, "slack", np.zeros(K))
        if self.iterations is None:
            object.__setattr__(self, "iterations", np.zeros(K, dtype=np.int64))
        if self.depths is None:
            object.__setattr__(self, "depths", np.full(self.errors.shape, np.nan))
        if self.row_excess is None:
            object.__setattr__(self, "row_excess", np.zeros(K))
        if self.lost_errors is None:
            object.__setattr__(self, "lost_errors", np.full(self.errors.shape, np.nan))
        elif np.shape(self.lost_errors) != self.errors.shape:
            raise ShapeError(
                f"lost_errors: expected the shape of errors, {self.errors.shape} (steps, points) [px], "
                f"got {np.shape(self.lost_errors)}"
            )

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
    def lost_step_error(self) -> FloatArray:
        """``(K,)`` on a lost step, the largest true pixel error over the points (`lost_errors`) [px];
        NaN where the step was seen or some point's true place is not known."""
        assert self.lost_errors is not None
        out = np.full(self.steps, np.nan)
        known = ~np.isnan(self.lost_errors).any(axis=1)
        out[known] = self.lost_errors[known].max(axis=1)
        return out

    @property
    def held(self) -> np.ndarray:
        """``(K,)`` bool: the robot held still because the step's time overran ``dt`` (no command)."""
        return np.asarray(self.status == "overrun")

    @property
    def solved(self) -> np.ndarray:
        """``(K,)`` bool: the solver chose the step (not lost, not overrun, not a braking step)."""
        return np.asarray(~self.held & (self.status != "lost"))

    @property
    def velocity_violation(self) -> np.ndarray:
        """``(K,)`` bool: some joint moved faster than its limit, ``|dq_i| > v_max,i (dt − tau_k) + 1e-9``."""
        span = np.maximum(self.dt - self.tau, 0.0)[:, None]
        return np.asarray((np.abs(self.dq) > self.v_max * span + LIMIT_TOL).any(axis=1))

    @property
    def row_violation(self) -> np.ndarray:
        """``(K,)`` bool: the step broke one of the period's inequality rows by more than 1e-6 (row units)."""
        assert self.row_excess is not None
        return np.asarray(self.row_excess > ROW_TOL)

    @property
    def acceleration(self) -> FloatArray:
        """``(K, n)`` joint accelerations ``(v_k − v_{k−1}) / dt`` [rad/s²], with ``v_{−1} = 0``."""
        v = self.joint_velocity
        previous = np.vstack((np.zeros((1, v.shape[1])), v[:-1]))
        return np.asarray((v - previous) / self.dt)

    @property
    def acceleration_ratio(self) -> FloatArray:
        """``(K,)`` the largest ``|Δv_i| / (a_max,i dt)`` over the joints at each step (0 without limits)."""
        assert self.a_max is not None
        limit = self.a_max
        a = np.abs(self.acceleration)
        ratio = np.divide(a, limit, out=np.zeros_like(a), where=np.isfinite(limit) & (limit > 0))
        return np.asarray(ratio.max(axis=1)) if ratio.size else np.zeros(self.steps)

    @property
    def acceleration_violation(self) -> np.ndarray:
        """``(K,)`` bool: some joint's velocity changed by more than ``a_max dt`` (1e-9 relative)."""
        return np.asarray(self.acceleration_ratio > 1.0 + LIMIT_TOL)

    @property
    def position_violation(self) -> np.ndarray:
        """``(K,)`` bool: after the step some joint is outside its position limits (by more than 1e-9 rad)."""
        return np.asarray(((self.q < self.q_min - LIMIT_TOL) | (self.q > self.q_max + LIMIT_TOL)).any(axis=1))

    def summary(self) -> dict[str, Any]:
        """Per-run figures (the keys of `SUMMARY_KEYS`).

        ``max_error_px`` and ``rms_error_px`` are the max and RMS over steps of e_k (lost steps left
        out); ``max_error_after_start_px`` and ``rms_error_after_start_px`` the same excluding step 0,
        whose error is the marker's jump from its starting pose to the sequence's first line;
        violation counts are numbers of steps (accelerations from ``joint_velocity``, with ``v = 0``
        before the first step; ``max_acceleration_ratio`` is the largest ``|Δv| / (a_max dt)``);
        solve times in µs over the steps the solver chose; ``max_slack_px`` the largest slack of
        soft rows; ``row_violations`` the steps that broke a row (`row_violation`: for a QP, the
        steps its soft rows needed a slack; for a baseline, which ignores rows, every step it broke one).
        ``max_error_after_start_with_lost_px`` and ``rms_error_after_start_with_lost_px`` count the lost
        steps too, at their true error (`lost_errors`: where the points were, outside the image), so
        that losing the marker does not make a run look better; NaN when some lost step's true error
        is not known (a point behind the camera, a real camera). ``max_summed_error_px`` is the 2016
        report's figure ("maxEuc_dU"): the largest, over the steps that saw every point (step 0
        included), of the sum over the points of their Euclidean pixel errors (the 2016 code summed
        into an integer).

        Returns
        -------
        dict
            The figures, keyed by `SUMMARY_KEYS`.
        """
        e = self.step_error
        ok = ~np.isnan(e)
        st = self.solve_time[self.solved] * 1e6
        after = e[1:][ok[1:]]
        assert self.slack is not None
        ratio = self.acceleration_ratio
        # The lost steps at their true error.
        hidden = self.lost_step_error
        fill = ~ok & ~np.isnan(hidden)
        whole = e.copy()
        whole[fill] = hidden[fill]
        every = whole[1:]
        complete = every.size > 0 and not np.isnan(every).any()
        # Summed over the points, on the steps that saw every point (a partial detection's sum is
        # not the 2016 figure: it would leave the missing points' errors out).
        whole_steps = ~np.isnan(self.errors).any(axis=1)
        summed = self.errors.sum(axis=1)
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
            "rms_error_after_start_px": float(np.sqrt(np.mean(after**2))) if after.size else float("nan"),
            "acceleration_violations": int(self.acceleration_violation.sum()),
            "max_acceleration_ratio": float(ratio.max()) if ratio.size else 0.0,
            "deadline_misses": int(np.count_nonzero(self.status == "deadline")),
            "max_slack_px": float(self.slack.max()) if self.slack.size else 0.0,
            "row_violations": int(self.row_violation.sum()),
            "max_error_after_start_with_lost_px": float(every.max()) if complete else float("nan"),
            "rms_error_after_start_with_lost_px": float(np.sqrt(np.mean(every**2))) if complete else float("nan"),
            "max_summed_error_px": float(summed[whole_steps].max()) if whole_steps.any() else float("nan"),
        }

    def to_npz(self, path: str | PathLike[str]) -> None:
        """Save every array (and ``dt``, ``params`` as JSON) to a NumPy ``.npz`` file.

        Parameters
        ----------
        path
            The file to write (NumPy appends ``.npz`` to a name without it); overwritten if it exists.
        """
        import json

        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("dt", "params")}
        arrays = {k: v for k, v in arrays.items() if v is not None}
        arrays["status"] = self.status.astype(str)
        np.savez(Path(path), dt=np.array(self.dt), params=np.array(json.dumps(self.params, default=str)), **arrays)

    @classmethod
    def from_npz(cls, path: str | PathLike[str]) -> Trace:
        """Load a trace written by `to_npz`.

        Parameters
        ----------
        path
            The ``.npz`` file `to_npz` wrote.

        Returns
        -------
        trace : Trace
            A trace with the saved arrays, ``dt`` [s] and ``params`` (decoded from JSON: a value that
            was not JSON was saved as its text).
        """
        import json
        import zipfile

        file = Path(path)
        if not file.is_file():
            raise MissingFileError(f"path: no trace file at {file}")
        try:
            with np.load(file, allow_pickle=False) as data:
                kwargs: dict[str, Any] = {k: data[k] for k in data.files if k not in ("dt", "params")}
                kwargs["dt"] = float(data["dt"])
                kwargs["params"] = json.loads(str(data["params"]))
        except (zipfile.BadZipFile, EOFError, OSError, KeyError, ValueError, TypeError) as exc:
            raise ShapeError(
                f"path: {file} is not a trace written by Trace.to_npz ({type(exc).__name__}: {exc})"
            ) from exc
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        missing = sorted(
            f.name
            for f in fields(cls)
            if f.default is MISSING and f.default_factory is MISSING and f.name not in kwargs
        )
        if unknown or missing:
            raise ShapeError(
                f"path: {file} is not a trace written by Trace.to_npz (unknown {unknown}, missing {missing})"
            )
        return cls(**kwargs)

    def to_csv(self, path: str | PathLike[str]) -> None:
        """Write one row a step, one column a quantity, with units in the header.

        Parameters
        ----------
        path
            The CSV file to write.
        """
        nq = self.q.shape[1]
        n = self.dq.shape[1]
        npts = self.errors.shape[1]
        header = ["step", "t [s]"]
        header += [f"q{i + 1} [rad]" for i in range(nq)]
        header += [f"dq{i + 1} [rad]" for i in range(n)]
        header += [f"qd{i + 1} [rad/s]" for i in range(n)]
        header += ["tool_x [m]", "tool_y [m]", "tool_z [m]", "tool_roll [rad]", "tool_pitch [rad]", "tool_yaw [rad]"]
        for j in range(npts):
            header += [f"u{j + 1} [px]", f"v{j + 1} [px]", f"error{j + 1} [px]"]
        header += ["step_error [px]", "tau [s]", "solve_time [us]", "status", "active_bounds", "lost"]
        header += [
            "velocity_violation",
            "position_violation",
            "acceleration_ratio",
            "slack [px]",
            "row_excess [row units]",
            "lost_error [px]",
        ]
        e = self.step_error
        vv, pv = self.velocity_violation, self.position_violation
        ar = self.acceleration_ratio
        assert self.slack is not None and self.row_excess is not None
        rx = self.row_excess
        hidden = self.lost_step_error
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
                row += [int(bool(vv[k])), int(bool(pv[k])), repr(float(ar[k])), repr(float(self.slack[k]))]
                row += [repr(float(rx[k])), repr(float(hidden[k]))]
                w.writerow(row)
