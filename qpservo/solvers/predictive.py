"""A predictive step: the joint steps of the next N periods planned together, the first one applied.

N is fixed (``horizon=N``) or, by default (``horizon="auto"``), follows the period: at least
`DEFAULT_HORIZON` periods spanning at least `DEFAULT_LOOKAHEAD` seconds (10 periods at ΔT >= 20 ms,
20 at 10 ms), at most `MAX_AUTO_HORIZON`.

Over the horizon the image model is ``s_{j+1} = s_j + Z dq_j + ŝ_j`` (``Z`` held at its current
value, ``ŝ_j = decay^j ŝ`` the target's predicted image motion in stage ``j``, ``ŝ`` the estimate's
motion per period). The error after stage ``j`` is
``e_{j+1} = e_0 − (1 + decay + … + decay^j) ŝ − Z D_j``, with ``D_j`` the joint displacement after
``j + 1`` steps, and the cost asks it to follow the servo's own reference,
``e_{j+1} → (1 − λ)^{j+1} e_0`` (with ``λ = 1``, zero at every stage; with ``N = 1`` this is exactly
the one-step QP).

The variables are the step changes ``Δ_j = dq_j − dq_{j−1}`` (``dq_{−1}`` the last period's step), so
that the acceleration limits, the constraints that bind most on a real arm, are simple bounds: the
condensed problem has ``n·moves`` variables (move blocking, below; ``n N`` with one move per stage),
a dense least-squares matrix ``(2M N, n·moves)``, and rows only where a velocity, position or braking
limit can bind within the horizon (about half the periods of the benchmark's acceleration runs);
velocity rows only at stage 1 and the stages that end a block (the step is linear in the stage
within a block).
The first stage carries the servo's own box (every limit, exactly, braking included) and its rows
(the field of view); later stages carry the velocity box, the acceleration box, the position limits
and, with braking, a linear inner bound of the viability condition ``v <= sqrt(2 a d)`` (the chord
through zero and the largest distance the horizon can reach). Optionally, later stages keep the
predicted pixels in the image too (soft rows).

The problem goes straight to the backend (any `QPBackend`: daqp, ProxQP, OSQP or a qpsolvers
name), warm-started from the last period's solution shifted by one stage (daqp warm-starts from its
own last active set instead). It is not run through `qpservo.solvers.QP`'s exact active-set
verification: the plan is an exact backend's optimum (daqp's) or an approximate one's (OSQP's,
ProxQP's), as the backend returns it. The applied step is clipped into the servo's box, so it
keeps every limit whatever the backend returns. A plan the backend fails on is solved once more
with a larger ridge (`RETRY_REGULARIZATION`: daqp has called feasible plans infeasible); a second
failure ends in the clipped least-norm step of the one-step task, as its status says.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from .._validation import FloatArray, Switch, as_finite_float, fixed_attribute, flag, positive_float
from ..bounds import Bounds
from ..errors import QpservoError, RangeError, SolverError
from .backends import QPBackend, backend_of
from .backends.base import as_answer
from .base import CheckedSolver, Step, StepStatus, finish_step
from .pinv import fallback_step
from .problem import LinearInequality, QPProblem, QuadraticTerm, slack_upper_bounds
from .qp import QP

__all__ = [
    "DEFAULT_DECAY",
    "DEFAULT_HORIZON",
    "DEFAULT_LOOKAHEAD",
    "DEFAULT_MOVES",
    "MAX_AUTO_HORIZON",
    "MAX_HORIZON",
    "RETRY_REGULARIZATION",
    "Predictive",
    "check_horizon",
    "check_moves",
]

log = logging.getLogger(__name__)

DEFAULT_HORIZON = 10
"""The fewest periods ``horizon="auto"`` plans (see ``docs/tracking.md`` for how it was chosen)."""

DEFAULT_LOOKAHEAD = 0.2
"""With ``horizon="auto"``, the least time the plan spans [s]: 20 periods at ΔT = 10 ms (see
``docs/tracking.md``: ten periods of 10 ms look too short a way ahead for an arm that needs
0.3-0.5 s to reach full speed)."""

MAX_AUTO_HORIZON = 40
"""The most periods ``horizon="auto"`` plans (the lookahead at ΔT = 5 ms): the condensed problem's
rows and build grow with the horizon; a faster loop that wants more passes ``horizon=N``."""

RETRY_REGULARIZATION = 1e-6
"""The relative ridge of the one re-solve after the backend fails on a plan (see `Predictive`)."""

HORIZON_LIMIT_WEIGHT = 1e2
"""Weight of the later stages' limit slacks [per rad²], relative to the Hessian's mean diagonal."""

DEFAULT_MOVES = 5
"""Default free moves over the horizon (see ``docs/tracking.md``)."""

DEFAULT_DECAY = 0.6
"""Default decay per stage of the predicted target motion (see ``docs/tracking.md``)."""


_NO_ROWS: dict[int, tuple[FloatArray, FloatArray]] = {}
_NO_CONTEXT = contextlib.nullcontext()
_SIDE_SIGN = np.array((1.0, -1.0))  # the sign of motion toward the upper (0) and the lower (1) limits


def _no_rows(total: int) -> tuple[FloatArray, FloatArray]:
    """Empty ``G`` (0, total) and ``h`` (0,), made once per size (empty: nothing can change them)."""
    G, h = np.zeros((0, total)), np.zeros(0)
    _NO_ROWS[total] = (G, h)
    return G, h


MAX_HORIZON = 1000
"""The longest horizon [periods]: the condensed problem's stage matrices grow as its square."""


def check_horizon(horizon: object) -> int:
    """A horizon: a whole number of periods in ``[1, MAX_HORIZON]`` (an int; not a bool or a float).

    Parameters
    ----------
    horizon
        The value to check.

    Returns
    -------
    horizon : int
        The horizon [periods].

    Raises
    ------
    RangeError
        If ``horizon`` is not an integer (a bool, a float), is < 1 or is above `MAX_HORIZON`.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)):
        raise RangeError(f"horizon: expected a whole number of periods >= 1, got {horizon!r}")
    h = int(horizon)
    if not 1 <= h <= MAX_HORIZON:
        raise RangeError(f"horizon: expected a whole number of periods in [1, {MAX_HORIZON}], got {h}")
    return h


def check_moves(moves: object, horizon: int) -> int:
    """Free moves: a whole number in ``[1, horizon]``, or None for ``horizon`` (every stage free).

    Parameters
    ----------
    moves
        The value to check, or None.
    horizon
        The checked horizon [periods] (`check_horizon`).

    Returns
    -------
    moves : int
        The number of free moves, ``horizon`` for None.

    Raises
    ------
    RangeError
        If ``moves`` is not an integer (a bool, a float) or is outside ``[1, horizon]``.
    """
    if moves is None:
        return horizon
    if isinstance(moves, bool) or not isinstance(moves, (int, np.integer)):
        raise RangeError(
            f"moves: expected a whole number of free moves in [1, horizon = {horizon}] or None, got {moves!r}"
        )
    m = int(moves)
    if not 1 <= m <= horizon:
        raise RangeError(f"moves: expected a whole number of free moves in [1, horizon = {horizon}] or None, got {m}")
    return m


class _Attempt(NamedTuple):
    """One backend solve of the plan: the checked answer (None if missing or not finite), whether the
    backend reported success, its status and iterations, whether it returned an answer the check
    refused, and ``(status, what)`` if it raised or missed the deadline (else None)."""

    x: FloatArray | None
    ok: bool
    status: str
    iterations: int
    rejected: bool
    failed: tuple[StepStatus, str] | None


class _Structure:
    """The parts of the condensed problem that depend only on the horizon, the moves and the decay.

    Stage 0 is a block of its own (its step is the one applied, in the servo's box); stages
    ``1..N−1`` are split into ``moves − 1`` contiguous blocks, shorter first, each with one step
    change ``u_b`` held over its stages (``Δ_j = u_{b(j)}``: a constant acceleration per block).
    """

    def __init__(self, N: int, decay: float, moves: int) -> None:
        j = np.arange(N)
        if moves >= N:
            block = j.copy()
        elif moves == 1:
            block = np.concatenate(([0], np.full(N - 1, -1)))  # later stages: no step change (hold dq_0)
        else:
            sizes = np.full(moves - 1, (N - 1) // (moves - 1))
            sizes[len(sizes) - (N - 1) % (moves - 1) :] += 1
            block = np.concatenate(([0], np.repeat(np.arange(1, moves), sizes)))
        self.blocks = int(block.max()) + 1
        E = np.zeros((N, self.blocks))
        held = block >= 0
        E[j[held], block[held]] = 1.0
        lower = (j[:, None] >= j[None, :]).astype(float)
        C2 = lower * (j[:, None] - j[None, :] + 1)
        self.C1 = lower.dot(E)  # dq_j = dq_{-1} + Σ_b C1[j,b] u_b
        self.C2 = C2.dot(E)  # D_j = (j+1) dq_{-1} + Σ_b C2[j,b] u_b: the displacement after j + 1 steps
        self.K = self.C2.T.dot(self.C2)  # H = K ⊗ ZᵀZ
        self.count = (j + 1).astype(float)
        self.count_column = self.count[:, None]  # (N, 1)
        self.stages = j[:, None].astype(float)  # (N, 1) stage index j
        self.travel = np.cumsum(decay**j)  # the target's travel after j + 1 periods, in units of ŝ
        starts = np.array([np.flatnonzero(block == b)[0] for b in range(self.blocks)])
        shift = block[np.minimum(starts + 1, N - 1)]  # block b's value next period: old block
        self.shift = np.where(shift >= 0, shift, np.arange(self.blocks))  # a held stage: keep its own
        # The later stages whose velocity rows keep every later stage: stage 1 and the stages that
        # end a block. Within a block the step changes by the same u_b each stage, so each joint's
        # step is linear in j there and lies between its values at the block's first and last
        # stages; a block's first stage lies between the last block's end and its own end, except
        # in the first later block, which starts from stage 0, in the servo's box (which may reach
        # beyond ±V: the velocity limit has the lowest priority and is relaxed first), hence stage 1.
        # Held stages (one move) repeat stage 0's step: stage 1's rows are theirs.
        ends = np.ones(N, dtype=bool)
        ends[:-1] = block[1:] != block[:-1]
        later = ends[1:] & (block[1:] >= 0)
        if N > 1:
            later[0] = True
        self.ends = np.flatnonzero(later) + 1


class Predictive(CheckedSolver):
    """Receding-horizon (model predictive) step: N periods planned as one QP, the first applied.

    Used through `qpservo.ImageServo`, which hands it the whole period (`solve_period`): the
    pixels, the target, the predicted target motion (``ImageServo(feedforward=...)``), the last
    velocity and the servo's limits. Called as a plain step solver (``solve(Z, dU, bounds)``), it
    is the one-step QP (`QP` on the same backend).

    Parameters
    ----------
    horizon
        N, the number of planned periods: a whole number in ``[1, MAX_HORIZON]`` (1: the one-step
        QP), or ``"auto"`` (default) for a plan that spans at least ``lookahead`` seconds and at
        least `DEFAULT_HORIZON` periods, at most `MAX_AUTO_HORIZON` (10 periods at ΔT >= 20 ms, 20
        at 10 ms, 40 at 5 ms; see `horizon_at`).
    backend
        The QP backend: ``"daqp"``, ``"proxqp"``, ``"osqp"``, a qpsolvers name or a `QPBackend`.
    decay
        The predicted target motion per period decays by this factor per stage, in (0, 1]: 1 holds
        the feed-forward constant over the horizon (constant velocity); less hedges against the
        target stopping (the sequences' marker moves along straight segments and stops at corners).
    moves
        Free moves over the horizon (move blocking), in ``[1, horizon]``, None for one per stage, or
        ``"auto"`` (default) for ``min(DEFAULT_MOVES, horizon)``:
        stage 0 is free (it is applied), the later stages share ``moves − 1`` step changes, each held
        over a block of stages (a constant acceleration per block). Fewer variables (``n·moves``
        instead of ``n·N``) make the QP cheaper; see ``docs/tracking.md`` for what it costs.
    field_of_view
        Keep the predicted pixels of later stages inside the image too (soft rows, with the margin and
        weight of the servo's `qpservo.limits.FieldOfView`; needs that limit). The first stage always
        has the servo's own field-of-view rows.
    regularization
        Relative weight of ``½ρ‖Δ‖²`` on the step changes (ρ = this × the mean diagonal of the
        Hessian), > 0: it makes the Hessian positive definite (``Z`` has fewer rows than joints).
    tolerance
        Backend tolerance, > 0.
    strict
        Raise `SolverError` instead of falling back.
    lookahead
        With ``horizon="auto"``, the least time the plan spans [s], > 0 (default
        `DEFAULT_LOOKAHEAD`); not allowed with a fixed horizon, which spans ``N ΔT``.

    Notes
    -----
    With ``horizon="auto"`` the horizon follows the period's ``dt``: the first period after
    construction or `reset` takes `horizon_at` exactly; later ones change it only when `horizon_at`
    moves by more than one period, so that a measured ``dt`` jittering about a multiple of
    ``lookahead`` does not rebuild the problem every period.

    Limits the planner knows (`VelocityLimit`, `AccelerationLimit`, `PositionLimit`,
    `FieldOfView`) shape every stage; any other limit (`JointDamper`, a limit of the user's) binds
    the first stage, the one applied, through the servo's box. The applied step is always inside
    the servo's box, whatever the backend returns. Without an `AccelerationLimit`, each later move
    is kept within ``±2 · scale · v_max (dt − tau)`` of the `VelocityLimit` (a hard box: the most a
    step inside the velocity box can change from one stage to the next), since the later stages'
    velocity rows are soft; without either, the moves have no box.
    """

    def __init__(
        self,
        horizon: int | Literal["auto"] = "auto",
        backend: str | QPBackend = "daqp",
        *,
        decay: float = DEFAULT_DECAY,
        moves: int | Literal["auto"] | None = "auto",
        field_of_view: bool = False,
        regularization: float = 1e-9,
        tolerance: float = 1e-9,
        strict: bool = False,
        lookahead: float | None = None,
    ) -> None:
        if isinstance(horizon, str) and horizon == "auto":
            self._lookahead: float | None = DEFAULT_LOOKAHEAD
            if lookahead is not None:
                self._lookahead = positive_float(lookahead, "lookahead", what="a time", units="s")
            self._floor = DEFAULT_HORIZON
        else:
            try:
                self._floor = check_horizon(horizon)
            except RangeError as exc:
                raise RangeError(
                    f'{exc} (or "auto": at least {DEFAULT_HORIZON} periods spanning the lookahead)'
                ) from None
            if lookahead is not None:
                raise RangeError(
                    f"lookahead: only with horizon='auto' (a fixed horizon of {self._floor} periods spans "
                    f"{self._floor} ΔT), got lookahead={lookahead!r}"
                )
            self._lookahead = None
        d = as_finite_float(decay, "decay")
        if not 0.0 < d <= 1.0:
            raise RangeError(f"decay: expected a factor per period in (0, 1], got {d}")
        self._decay = d
        self.regularization = regularization
        self._tolerance = positive_float(tolerance, "tolerance", what="a tolerance")
        self.one_step = QP(backend, tolerance=self._tolerance, strict=strict)
        self._last: FloatArray | None = None  # the last plan (moves and slacks), for the warm start
        self._capacity = 0  # rows of the last problem (padded), and its variables
        self._total = 0
        self._total_moves = 0  # the moves' variables of that problem (its slacks are the rest)
        self.backend = backend  # a name or an instance: the setter makes the backend
        self.field_of_view = field_of_view
        self._strict = flag(strict, "strict")
        if not (isinstance(moves, str) and moves == "auto"):
            check_moves(moves, self._floor)  # every horizon "auto" takes is >= the floor
        self._moves_setting = moves
        self._structures: dict[int, tuple[_Structure, int]] = {}
        self._horizon = self._moves = 0
        self._use(self._floor)
        self._chosen = False  # whether a period has chosen the horizon since construction or reset
        # The limits the planner knows, by the ids of the servo's limits (which it holds, so that no
        # other object can take an id); and the boxes of the last period's timing and limits.
        self._known: tuple[tuple[int, ...], tuple[Any, Any, Any, Any], tuple[Any, ...]] | None = None
        self._timing: tuple[tuple[Any, ...], tuple[FloatArray, FloatArray, FloatArray, FloatArray], Any] | None = None
        self._grow: FloatArray = np.zeros(0)  # (N, n) j A for the cached timing (see _period_limits)
        self._braking_slope: FloatArray | None = None  # 2 a_max of the cached robot, None if not finite

    # -- the backend and the switches: assignable, checked ----------------------------------------
    @property
    def backend(self) -> QPBackend:
        """The horizon's QP backend. Assigning a name or a `QPBackend` checks it, renames the planner
        (``mpc-NAME``) and drops the plan; `one_step`, the plain-solver QP, keeps its own."""
        return self._backend

    @backend.setter
    def backend(self, value: str | QPBackend) -> None:
        self._backend, self.backend_name = backend_of(value, tolerance=self._tolerance)
        self.name = f"mpc-{self.backend_name}"
        self._last = None
        self._capacity = self._total = self._total_moves = 0

    field_of_view = Switch("Keep the later stages' predicted pixels in the image (a bool).")

    @property
    def strict(self) -> bool:
        """Raise `SolverError` instead of falling back (the planner and `one_step`); assignable (a bool)."""
        return self._strict

    @strict.setter
    def strict(self, value: bool) -> None:
        self._strict = flag(value, "strict")
        self.one_step.strict = self._strict

    # -- the planner's shape: fixed (it builds the condensed problem's structure) ----------------
    @property
    def horizon(self) -> int:
        """N, the planned periods: the fixed horizon, or with ``horizon="auto"`` the last period's
        (`DEFAULT_HORIZON` before the first); not assignable (it shapes the condensed problem)."""
        return self._horizon

    @horizon.setter
    def horizon(self, value: int) -> None:
        raise fixed_attribute("horizon", self, "planner", "it shapes the condensed problem")

    @property
    def decay(self) -> float:
        """The predicted target motion's decay per stage; fixed (it is in the condensed problem)."""
        return self._decay

    @decay.setter
    def decay(self, value: float) -> None:
        raise fixed_attribute("decay", self, "planner", "it shapes the condensed problem")

    @property
    def moves(self) -> int:
        """The free moves over the horizon; fixed (they shape the condensed problem)."""
        return self._moves

    @moves.setter
    def moves(self, value: int) -> None:
        raise fixed_attribute("moves", self, "planner", "they shape the condensed problem")

    @property
    def lookahead(self) -> float | None:
        """With ``horizon="auto"``, the least time the plan spans [s]; None for a fixed horizon; fixed."""
        return self._lookahead

    @lookahead.setter
    def lookahead(self, value: float | None) -> None:
        raise fixed_attribute("lookahead", self, "planner", "it chooses the horizon")

    def horizon_at(self, dt: float) -> int:
        """The horizon a period of ``dt`` plans, before the hysteresis (see Notes of the class).

        Parameters
        ----------
        dt
            Control period [s], > 0.

        Returns
        -------
        int
            The fixed horizon; or with ``horizon="auto"``, the fewest periods spanning ``lookahead``,
            at least `DEFAULT_HORIZON` and at most `MAX_AUTO_HORIZON`.

        Raises
        ------
        RangeError, NonFiniteError, ShapeError
            If ``dt`` is not > 0, not finite, or not a number.
        """
        return self._periods(positive_float(dt, "dt", what="a control period", units="s"))

    def _periods(self, dt: float) -> int:
        """`horizon_at` for a checked ``dt``."""
        if self._lookahead is None:
            return self._floor
        # Within a relative 1e-9 of a whole number counts as that number (0.3 / 0.01 = 29.999999999999996).
        ratio = self._lookahead / dt * (1.0 - 1e-9)
        if not ratio < MAX_AUTO_HORIZON:  # also a ratio beyond float range (a subnormal dt)
            return MAX_AUTO_HORIZON
        return max(self._floor, math.ceil(ratio))

    def _use(self, N: int) -> None:
        """Plan ``N`` periods from now on (its structure made once, then kept)."""
        made = self._structures.get(N)
        if made is None:
            setting = self._moves_setting
            moves = N  # None: one per stage
            if isinstance(setting, str):  # "auto"
                moves = min(DEFAULT_MOVES, N)
            elif setting is not None:
                moves = int(setting)
            made = (_Structure(N, self._decay, moves), moves)
            self._structures[N] = made
        self._structure, self._moves = made
        self._horizon = N

    def _choose_horizon(self, dt: float) -> None:
        """With ``horizon="auto"``, the horizon of a period of ``dt`` (with the hysteresis)."""
        want = self._periods(dt) if dt > 0.0 else self.horizon_at(dt)  # a context of the user's: named error
        if want != self._horizon and (not self._chosen or abs(want - self._horizon) > 1):
            self._use(want)
            self._last = None  # a plan of another horizon: its stages say nothing of this one's
        self._chosen = True

    @property
    def tolerance(self) -> float:
        """The backends' tolerance; fixed (the backends are built with it)."""
        return self._tolerance

    @tolerance.setter
    def tolerance(self, value: float) -> None:
        raise fixed_attribute("tolerance", self, "planner", "its backends are built with it")

    @property
    def regularization(self) -> float:
        """Relative weight of ``½ρ‖Δ‖²`` on the step changes, > 0; assigning one checks it."""
        return self._regularization

    @regularization.setter
    def regularization(self, value: float) -> None:
        self._regularization = positive_float(value, "regularization", what="a relative weight")

    # -- the plain solver interface: the one-step QP ----------------------------------------------
    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
    ) -> Step:
        """The one-step QP (there is no period to plan from: no pixels, target or last velocity).

        Forgets the last plan (the next period's solve starts cold).

        Parameters
        ----------
        Z
            ``(2N, n)`` image Jacobian [px/rad], float64, finite (not checked).
        dU
            ``(2N,)`` commanded pixel change [px], float64, finite (not checked).
        bounds
            The box on ``dq`` [rad] (`qpservo.Bounds`, ``n`` joints).
        constraints
            Checked inequality rows ``G dq <= h`` (as `check_constraints` returns them).
        terms
            Checked objective terms (as `check_terms` returns them).
        deadline
            Time budget of the solve [s], > 0 (as `check_deadline` returns it), or None for no limit.

        Returns
        -------
        step : Step
            The step of the one-step QP (`one_step`): ``dq`` ``(n,)`` [rad], finite and inside
            ``bounds``.
        """
        self._last = None
        return self.one_step.solve_trusted(Z, dU, bounds, constraints, terms, deadline)

    # -- the period ------------------------------------------------------------------------------
    def solve_period(
        self,
        context: Any,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        *,
        limits: Sequence[Any],
        gain: float,
        deadline: float | None,
    ) -> Step:
        """The first step of the plan over the horizon.

        Parameters
        ----------
        context
            The period's `qpservo.limits.StepContext` (pixels, target, ``Z``, predicted target
            motion, ``v_prev``, the robot).
        dU
            ``(2M,)`` the one-step task's error [px] (for the step's objective and the fallback).
        bounds
            The servo's box on this period's step [rad] (every limit, braking included).
        constraints
            The servo's rows on this period's step.
        terms
            The servo's objective terms on this period's step.
        limits
            The servo's limits, which shape the later stages.
        gain
            λ, the servo's gain: the reference decays as ``(1 − λ)^j``.
        deadline
            Time budget [s] or None.

        Returns
        -------
        Step
            ``dq`` always inside ``bounds``; status ``optimal``, or ``fallback`` / ``deadline`` with
            the clipped least-norm step of the one-step task when the horizon's solve failed.
        """
        t0 = time.perf_counter()
        Z = context.Z
        if Z is None or context.pixels is None or context.target is None:
            return self.solve_trusted(Z, dU, bounds, constraints, terms, deadline)
        n = Z.shape[1]
        try:
            problem = self.build_period(context, bounds, constraints, terms, limits=limits, gain=gain)
        except QpservoError:
            raise  # a planner the servo's limits cannot serve (field_of_view without FieldOfView): say so
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:  # pragma: no cover - defensive
            log.exception("predictive step: building the horizon failed")
            return self._fallback(Z, dU, bounds, None, StepStatus.FALLBACK, f"building the horizon failed: {exc}", t0)
        name = getattr(self.backend, "name", type(self.backend).__name__)
        x, ok, status, iterations, rejected, failed = self._call(problem, self._shifted(problem.nx, n), deadline, t0)
        if failed is not None:
            kind, what = failed
            why = f"{name} raised {what}" if kind is StepStatus.FALLBACK else f"{name} missed {what}"
            return self._fallback(Z, dU, bounds, problem, kind, why, t0, iterations)
        message = ""
        if (x is None or not ok) and self._regularization < RETRY_REGULARIZATION:
            # A plan always exists (the later stages' rows are soft, the first stage's box is the
            # servo's), but daqp, a dual method, has called such problems infeasible: the null
            # direction of Z in each move leaves H with eigenvalues of the ridge's size. Once more
            # with the ridge the one-step QP gives rows (`qp.ROW_REGULARIZATION`).
            first = f"{name}: non-finite answer" if rejected else f"{name} failed ({status})"
            H = problem.H.copy()
            H.flat[:: problem.nx + 1] += RETRY_REGULARIZATION - self._regularization
            problem = problem._replace(H=H, rho=RETRY_REGULARIZATION)
            x, ok, status, more, rejected, failed = self._call(problem, None, deadline, t0)
            iterations += more
            if failed is not None:
                kind, what = failed
                again = "then raised" if kind is StepStatus.FALLBACK else "the re-solve missed"
                return self._fallback(Z, dU, bounds, problem, kind, f"{first}; {again} {what}", t0, iterations)
            if x is None or not ok:
                why = f"{first}; with the ridge {RETRY_REGULARIZATION:g} too ({status})"
                return self._fallback(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, iterations)
            message = f"horizon: {first}; re-solved with the ridge {RETRY_REGULARIZATION:g}"
            log.info("predictive step: %s", message)
        if x is None or not ok:
            why = f"{name}: non-finite answer" if rejected else f"{name} failed: {status}"
            return self._fallback(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, iterations)
        self._last = x
        p = context.v_prev * (context.dt - context.tau)
        dq = np.minimum(np.maximum(x[:n] + p, bounds.lb), bounds.ub)
        if not math.isfinite(dq.dot(dq)) and not np.isfinite(dq).all():  # x + p past float range
            why = "the planned step is not finite (the problem overflows float range)"
            return self._fallback(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, int(iterations))
        slack = max(float(x[problem.n :].max()), 0.0) if problem.nx > problem.n else 0.0
        return finish_step(
            Z, dU, bounds, dq, StepStatus.OPTIMAL, t0, iterations=int(iterations), slack=slack, message=message
        )

    def _call(self, problem: QPProblem, x0: FloatArray | None, deadline: float | None, t0: float) -> _Attempt:
        """One backend solve within what is left of the deadline (the workspace reset if it raised
        or took too long)."""
        budget = None if deadline is None else max(deadline - (time.perf_counter() - t0), 0.0)
        try:
            result = self.backend.solve(problem, x0=x0, time_limit=budget)
            x = as_answer(result.x, problem.nx)
            ok, status, iterations = bool(result.ok), result.status, int(result.iterations)
        except Exception as exc:  # a backend of the user's may raise: it must not stop the loop
            self.backend.reset()
            return _Attempt(None, False, "", 0, False, (StepStatus.FALLBACK, f"{type(exc).__name__}: {exc}"))
        rejected = x is None and result.x is not None
        if deadline is not None and time.perf_counter() - t0 > deadline:
            self.backend.reset()
            late = (StepStatus.DEADLINE, f"the deadline of {deadline * 1e3:.3g} ms ({status})")
            return _Attempt(x, ok, status, iterations, rejected, late)
        return _Attempt(x, ok, status, iterations, rejected, None)

    def _shifted(self, nx: int, n: int) -> FloatArray | None:
        """The last plan moved one stage on (each block takes the value of the block it moves into)."""
        last = self._last
        if last is None or last.shape[0] != nx:
            return None
        x = last.copy()
        length = self._structure.blocks * n
        x[:length] = last[:length].reshape(-1, n)[self._structure.shift].ravel()
        return x

    def _fallback(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        problem: QPProblem | None,
        status: StepStatus,
        why: str,
        t0: float,
        iterations: int = 0,
    ) -> Step:
        if self.strict:
            raise SolverError(f"horizon: {why}", problem=problem)
        log.warning("predictive step: %s; falling back to the clipped least-norm step", why)
        self._last = None
        return fallback_step(Z, dU, bounds, status, f"horizon: {why}", t0, iterations)

    def target_travel(self, context: Any) -> FloatArray:
        """The target's predicted image motion after ``1..N`` periods, ``(N, 2M)`` [px].

        The period's feed-forward ``ŝ`` (``context.feedforward``, per period) decaying by ``decay``
        per stage: row ``j`` is ``(1 + decay + … + decay^j) ŝ``; zeros without one (the target
        assumed still). Override it for another motion model (a preview of the true path, say).

        Parameters
        ----------
        context
            The period's `qpservo.limits.StepContext` (uses ``feedforward``, ``(M, 2)`` [px] or None,
            and ``Z``'s number of rows).

        Returns
        -------
        travel : ndarray
            ``(N, 2M)`` for the horizon ``N``: row ``j`` the target's image displacement after
            ``j + 1`` periods [px], ordered ``u1, v1, u2, v2, ...``.
        """
        ff = context.feedforward
        if ff is None:
            return np.zeros((self._horizon, context.Z.shape[0]))
        return self._structure.travel[:, None] * ff.ravel()  # the outer product, without np.outer's overhead

    def build_period(
        self,
        context: Any,
        bounds: Bounds,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
        *,
        limits: Sequence[Any] = (),
        gain: float = 1.0,
    ) -> QPProblem:
        """The condensed QP of a period, in the moves ``u`` (and one slack per soft row set).

        Parameters
        ----------
        context
            The period's `qpservo.limits.StepContext`, as `solve_period`'s.
        bounds
            The servo's box on this period's step [rad].
        constraints
            The servo's rows on this period's step.
        terms
            The servo's objective terms on this period's step.
        limits
            The servo's limits, which shape the later stages.
        gain
            λ, the servo's gain: the reference decays as ``(1 − λ)^j``.

        Returns
        -------
        QPProblem
            ``min ½ xᵀHx + fᵀx`` over ``x = (u_0 … u_{B−1}, σ)``, divided through by ``scale``; the
            applied step is ``dq_0 = v_prev (dt − tau) + u_0``.
        """
        ctx = context
        if self._lookahead is not None:
            self._choose_horizon(ctx.dt)
        st = self._structure
        N = self._horizon
        nb = st.blocks
        Z = ctx.Z
        m2, n = Z.shape
        nx = nb * n
        robot = ctx.robot
        dt = ctx.dt
        span = dt - ctx.tau
        p = ctx.v_prev * span  # the last step, continued
        e0 = (ctx.target - ctx.pixels).ravel()

        # Task: stage j's error ‖Σ_b C2[j,b] Z u_b − b_j‖², b_j = r_j e0 − travel_j − (j+1) Z p.
        travel = self.target_travel(ctx)
        Zp = Z.dot(p)
        if gain == 1.0:
            Bm = e0 - travel - st.count_column * Zp  # (N, 2M)
        else:
            reference = 1.0 - (1.0 - gain) ** st.count  # the share of e0 removed after j + 1 steps
            Bm = reference[:, None] * e0 - travel - st.count_column * Zp
        ZtZ = Z.T.dot(Z)
        H = (st.K[:, None, :, None] * ZtZ[None, :, None, :]).reshape(nx, nx)
        f = -(Z.T.dot(Bm.T).dot(st.C2)).T.ravel()  # −Aᵀb: block b is −Zᵀ Σ_j C2[j,b] b_j

        velocity, accel, position, fov = self._limits_known(limits)
        V, A, lb_later, ub_later = self._period_limits(robot, dt, span, velocity, accel, n)
        lo0, hi0 = bounds.lb, bounds.ub
        lb = lb_later.copy()
        ub = ub_later.copy()
        lb[:n] = lo0 - p
        ub[:n] = hi0 - p

        later = None
        if N > 1 and (velocity is not None or position is not None):
            later = self._limit_rows(ctx, st, p, V, A, lo0, hi0, velocity, position)

        # Soft row sets, one slack each. The later stages' limits are soft (a plan that cannot keep
        # every limit must still give a step: the applied one is kept safe by the servo's box).
        scale = max(float(H.trace()) / nx, 1.0)
        soft: list[tuple[FloatArray, FloatArray, float]] = []
        if later is not None:
            soft.append((later[0], later[1], HORIZON_LIMIT_WEIGHT * scale))
        hard: list[tuple[FloatArray, FloatArray]] = []
        for c in constraints:
            G = np.zeros((c.G.shape[0], nx))
            G[:, :n] = c.G
            h = c.h - c.G.dot(p)
            if c.soft:
                soft.append((G, h, c.weight))
            else:
                hard.append((G, h))
        if self.field_of_view and N > 1:
            if fov is None:
                raise RangeError("field_of_view: Predictive(field_of_view=True) needs a FieldOfView limit on the servo")
            top, bottom = fov.image_box(ctx.camera, m2 // 2)
            # Stage j's pixels (j >= 1): s0 + travel_j + (j+1) Z p + Σ_b C2[j,b] Z u_b.
            pred = (st.C2[1:, None, :, None] * Z[None, :, None, :]).reshape((N - 1) * m2, nx)
            offset = (ctx.pixels.ravel() + travel[1:] + st.count[1:, None] * Zp).ravel()
            limits_hi = np.tile(top, N - 1)
            limits_lo = np.tile(bottom, N - 1)
            soft.append(
                (np.vstack((pred, -pred)), np.concatenate((limits_hi - offset, offset - limits_lo)), fov.weight)
            )
        for t in terms:
            P = np.asarray(t.P)
            if P.ndim == 1:
                H[:n, :n] += np.diag(P)
                f[:n] += t.r + P * p
            else:
                H[:n, :n] += P
                f[:n] += t.r + P.dot(p)

        inv = 1.0 / scale
        # A soft set the last problem had and this one has not (the later stages' rows come and go)
        # keeps its slack, idle (no rows, so 0), so that the problem keeps its shape and the backend
        # updates its workspace instead of setting it up afresh.
        kept = self._capacity and self._total_moves == nx and self._total > nx + len(soft)
        idle = self._total - nx - len(soft) if kept else 0
        ns = len(soft) + idle
        total = nx + ns
        ridge = self._regularization
        if ns == 0:
            H *= inv
            H.flat[:: nx + 1] += ridge
            Hs, fs, lbs, ubs = H, f * inv, lb, ub
        else:
            Hs = np.zeros((total, total))
            Hs[:nx, :nx] = H
            Hs *= inv
            Hs.flat[:: total + 1] += ridge
            for j in range(len(soft), ns):
                Hs[nx + j, nx + j] += HORIZON_LIMIT_WEIGHT  # an idle slack: weighted as the later stages'
            fs = np.zeros(total)
            fs[:nx] = f * inv
            lbs = np.concatenate((lb, np.zeros(ns)))
            ubs = np.concatenate((ub, slack_upper_bounds(ns)))
        rows = [G for G, _ in hard] + [G for G, _, _ in soft]
        if rows:
            # Rows padded with empty ones (0 <= 1) up to a capacity that only grows: the problem keeps
            # its shape from period to period, so the backend updates its workspace instead of
            # setting it up afresh.
            m = sum(G.shape[0] for G in rows)
            if m > self._capacity or total != self._total:
                self._capacity = max(m, 2 * self._capacity if total == self._total else 0, 8)
                self._total = total
                self._total_moves = nx
            Gs = np.zeros((self._capacity, total))
            r = 0
            for i, G in enumerate(rows):
                Gs[r : r + G.shape[0], :nx] = G
                j = i - len(hard)
                if j >= 0:
                    # Soft set j: G x <= h + σ_j, σ_j >= 0, with ½ weight σ_j² in the cost.
                    Gs[r : r + G.shape[0], nx + j] = -1.0
                    Hs[nx + j, nx + j] += soft[j][2] * inv
                r += G.shape[0]
            hs = np.empty(self._capacity)  # np.ones is a Python wrapper: fill costs less
            hs.fill(1.0)
            if len(rows) == 1:
                hs[:m] = soft[0][1] if soft else hard[0][1]
            else:
                hs[:m] = np.concatenate([h for _, h in hard] + [h for _, h, _ in soft])
        elif self._capacity and total == self._total:
            Gs, hs = np.zeros((self._capacity, total)), np.empty(self._capacity)
            hs.fill(1.0)
        else:
            Gs, hs = _NO_ROWS[total] if total in _NO_ROWS else _no_rows(total)
        return QPProblem(Hs, fs, lbs, ubs, Gs, hs, ridge, scale, nx)

    def _period_limits(
        self, robot: Any, dt: float, span: float, velocity: Any, accel: Any, n: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The velocity box ``V`` and acceleration box ``A`` of a stage [rad] (``A = 2V`` without an
        acceleration limit), and the moves' box ``(B n,)`` for the later stages (stage 0's part to be
        set), cached for the period's timing."""
        # Keyed on what can change: the robot's limits and each limit's scale, and the period's
        # timing. The ids are of objects the cache holds (``refs``), so no other object can take them.
        joint = robot.limits
        key = (
            id(joint),
            self._horizon,
            dt,
            span,
            id(velocity),
            None if velocity is None else velocity.scale,
            id(accel),
            None if accel is None else accel.scale,
        )
        cached = self._timing
        if cached is not None and cached[0] == key:
            return cached[1]
        V = robot.limits.v_max * (velocity.scale * span) if velocity is not None else np.full(n, math.inf)
        A = robot.a_max * (accel.scale * dt * span) if accel is not None else 2.0 * V
        ub = np.tile(A, self._structure.blocks)
        out = (V, A, -ub, ub)
        stages = self._structure.stages
        if math.isfinite(A.sum()):
            self._grow = stages * A  # (N, n): how much farther stage j's step can go than stage 0's
        else:
            with np.errstate(invalid="ignore"):
                self._grow = np.where(stages == 0.0, 0.0, stages * A)  # 0 · inf is 0 here
        a_max = robot.a_max
        finite = np.isfinite(a_max)
        slope: FloatArray | None = 2.0 * a_max  # 2 a_max [rad/s²]
        if not finite.all():
            # NaN where a joint has no acceleration limit: it gets no braking rows (NaN compares
            # false), the others keep theirs; None when no joint has one.
            slope = np.where(finite, 2.0 * a_max, math.nan) if finite.any() else None
        self._braking_slope = slope
        self._timing = (key, out, (joint, velocity, accel))
        return out

    def _limits_known(self, limits: Sequence[Any]) -> tuple[Any, Any, Any, Any]:
        """The servo's velocity, acceleration, position and field-of-view limits (or None), cached."""
        known = self._known
        ids = tuple(map(id, limits))
        if known is not None and known[0] == ids:
            return known[1]
        from ..limits import AccelerationLimit, FieldOfView, PositionLimit, VelocityLimit

        found = tuple(
            next((lim for lim in limits if isinstance(lim, kind)), None)
            for kind in (VelocityLimit, AccelerationLimit, PositionLimit, FieldOfView)
        )
        self._known = (ids, found, tuple(limits))  # type: ignore[assignment]  # the limits held: their ids stay theirs
        return found  # type: ignore[return-value]

    def _limit_rows(
        self,
        ctx: Any,
        st: _Structure,
        p: FloatArray,
        V: FloatArray,
        A: FloatArray,
        lo0: FloatArray,
        hi0: FloatArray,
        velocity: Any,
        position: Any,
    ) -> tuple[FloatArray, FloatArray] | None:
        """The later stages' velocity, position and braking rows ``(G, h)``, only where a stage can
        reach them (None: nowhere); velocity rows only at stage 1 and the ends of blocks
        (`_Structure.ends`).

        Both directions are handled at once: index 0 of the leading axis is motion toward ``+``
        (the upper limits), index 1 toward ``−``, each as a non-negative distance.
        """
        n = p.shape[0]
        span = ctx.dt - ctx.tau
        # How far each stage's step can go toward each side (per joint), ignoring the velocity box:
        # stage 0 within the servo's box, then A more per stage (a superset with blocks).
        grow = self._grow  # (N, n), kept for the period's timing by _period_limits
        step = np.empty((2, *grow.shape))  # (2, N, n)
        np.add(grow, hi0, out=step[0])
        np.subtract(grow, lo0, out=step[1])
        coefs: list[FloatArray] = []
        sides: list[FloatArray] = []
        joints: list[FloatArray] = []
        hs: list[FloatArray] = []
        sign = _SIDE_SIGN

        def add(coef: FloatArray, side: np.ndarray, joint: np.ndarray, h: FloatArray) -> None:
            coefs.append(coef)
            sides.append(sign[side])
            joints.append(joint)
            hs.append(h)

        if velocity is not None:
            # Velocity: |dq_j| <= V at stage 1 and the stages that end a block (which keeps the stages
            # between, see `_Structure.ends`), where the stage can reach it.
            ends = st.ends
            side, s, k = np.nonzero(step[:, ends] > V)
            if s.size:
                s = ends[s]
                add(st.C1[s], side, k, V[k] - sign[side] * p[k])
        if position is not None:
            below, above = ctx.robot.position_margins(ctx.q)
            np.minimum(step, V, out=step)
            slope = self._braking_slope  # 2 a_max, times the deceleration the position limit counts on
            if slope is not None and position.deceleration != 1.0:
                slope = slope * position.deceleration
            self._position_rows(st, p, step, span, position, add, slope, below, above)
        if not coefs:
            return None
        if len(coefs) == 1:  # one kind of row (most periods: velocity): nothing to join
            coef, side_sign, joint, h = coefs[0], sides[0], joints[0], hs[0]
        else:
            coef = np.concatenate(coefs)  # (r, B): each row's coefficients on the moves of its joint
            side_sign, joint, h = np.concatenate(sides), np.concatenate(joints), np.concatenate(hs)
        r = coef.shape[0]
        G = np.zeros((r, st.blocks, n))
        G[np.arange(r), :, joint] = coef * side_sign[:, None]
        return G.reshape(r, st.blocks * n), h

    @staticmethod
    def _position_rows(
        st: _Structure,
        p: FloatArray,
        step: FloatArray,
        span: float,
        position: Any,
        add: Any,
        slope: FloatArray | None,
        below: FloatArray,
        above: FloatArray,
    ) -> None:
        """Position and braking rows of the later stages; ``step`` ``(2, N, n)`` is how far each
        stage's step can go toward each side, within the velocity box; ``slope`` is ``2 a_max``
        (NaN for a joint without an acceleration limit: no braking rows for it; None when no joint has
        one); ``below`` and ``above`` the distances to the limits [rad]."""
        margin = np.empty((2, p.shape[0]))  # the distance to the limit on each side
        margin[0] = above
        margin[1] = below
        cum = step.cumsum(axis=1)  # (2, N, n): the farthest the path gets toward each side
        reach = cum[:, -1]
        if position.braking and slope is not None:
            # The chord slope κ of v <= sqrt(2 a d) through the nearest the horizon gets to the limit.
            kappa = np.sqrt(slope / np.maximum(margin + np.maximum(reach[::-1], 0.0), 1e-9)) * span
            # The fastest a stage goes toward a limit, against κ × the nearest it gets: nothing binds?
            clear = step[:, -1] <= kappa * (margin - reach)
            if not clear.all() and math.isnan(slope.sum()):
                # A joint without an acceleration limit (κ NaN) has no braking row: only its position.
                clear |= np.isnan(slope) & (reach <= margin)
            if clear.all():
                return
            finite = math.isfinite(margin.sum())
            with np.errstate(invalid="ignore") if not finite else _NO_CONTEXT:
                brake = step[:, 1:] > kappa[:, None, :] * (margin[:, None, :] - cum[:, 1:])
            if not finite:
                brake &= np.isfinite(margin)[:, None, :]
        elif (reach <= margin).all():
            return
        else:
            brake = None
        sign = _SIDE_SIGN
        # Positions: q + D_j within the limits where stage j can reach them.
        side, s, k = np.nonzero(cum[:, 1:] > margin[:, None, :])
        if s.size:
            s += 1
            add(st.C2[s], side, k, margin[side, k] - sign[side] * st.count[s] * p[k])
        if brake is not None:
            # Braking: v_j <= κ d_j, a linear inner bound of v <= sqrt(2 a d) on the distances reached.
            side, s, k = np.nonzero(brake)
            if s.size:
                s += 1
                kk = kappa[side, k]
                add(
                    st.C1[s] + kk[:, None] * st.C2[s],
                    side,
                    k,
                    kk * margin[side, k] - sign[side] * p[k] * (1.0 + kk * st.count[s]),
                )

    def reset(self) -> None:
        """Forget the plan (the warm start) and the backend workspaces."""
        self._last = None
        self._capacity = self._total = self._total_moves = 0
        self._chosen = False
        self.backend.reset()
        self.one_step.reset()

    def __repr__(self) -> str:
        return (
            f"Predictive(horizon={'auto' if self._lookahead is not None else self._horizon!r}, "
            f"backend={self.backend_name!r}, decay={self.decay!r}, field_of_view={self.field_of_view!r}"
            + (f", lookahead={self._lookahead!r})" if self._lookahead is not None else ")")
        )
