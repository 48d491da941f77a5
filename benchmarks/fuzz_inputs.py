"""The bad-input catalogue: every public entry point, every argument, values it must refuse.

Each case calls one entry point with one bad argument (the others valid) and expects an exception
that derives from `qpservo.errors.QpservoError` whose message names the argument (the message
contains the name as a word, usually as ``name: expected ...``). The outcomes:

- *typed, named*: as it should be;
- *typed, not named*: a qpservo error whose message does not say which argument;
- *untyped*: any other exception (``TypeError``, ``AttributeError``, ...);
- *accepted*: no exception at all, for a value that is not valid;
- *warned*: a ``RuntimeWarning`` from qpservo's code on the way (the tests turn those into errors).

Items of issue 13's catalogue (defect 9) are marked ``issue``.
"""

from __future__ import annotations

import math
import re
import tempfile
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import pa10_models
from qpservo import (
    QP,
    AccelerationLimit,
    Bounds,
    Camera,
    DampedLeastSquares,
    FieldOfView,
    ImageServo,
    JointDamper,
    LinearInequality,
    PositionLimit,
    Posture,
    ProjectedPoints,
    PseudoInverse,
    QuadraticTerm,
    VelocityLimit,
    joint_step_bounds,
    load_sequence,
    make_context,
    marker_points,
    motion_time,
    simulate,
)
from qpservo.errors import QpservoError

__all__ = ["BadCase", "catalogue", "run_catalogue"]


@dataclass(frozen=True)
class BadCase:
    """One bad call.

    Attributes
    ----------
    entry
        The entry point (``Camera``, ``QP.solve``, ...).
    argument
        The argument that is bad (what the message must name).
    value
        A short text of the bad value.
    call
        Makes the call.
    issue
        Whether issue 13's catalogue lists it.
    names
        Other words that count as naming the argument (``"width, height"``).
    """

    entry: str
    argument: str
    value: str
    call: Callable[[], Any]
    issue: bool = False
    names: tuple[str, ...] = ()


def _named(message: str, case: BadCase) -> bool:
    return any(re.search(rf"(?<![\w.]){re.escape(name)}(?![\w])", message) for name in (case.argument, *case.names))


def catalogue() -> list[BadCase]:
    """Every case (built lazily: the calls run in `run_catalogue`)."""
    robot, camera = pa10_models()
    home = np.array(robot.home)
    n = robot.n
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(6, n)) * 1e3
    dU = np.full(6, 10.0)
    box = Bounds(np.full(n, -0.01), np.full(n, 0.01))
    pixels = np.array([[500.0, 380.0], [540.0, 380.0], [500.0, 420.0]])
    target = pixels + 5.0
    cases: list[BadCase] = []

    def add(
        entry: str,
        argument: str,
        value: str,
        call: Callable[[], Any],
        *,
        issue: bool = False,
        names: tuple[str, ...] = (),
    ) -> None:
        cases.append(BadCase(entry, argument, value, call, issue, names))

    # -- Camera --------------------------------------------------------------------------------
    good = {"fx": 800.0, "fy": 800.0, "cx": 512.0, "cy": 384.0, "width": 1024, "height": 768}
    bad_numbers: list[tuple[str, Any]] = [
        ("'abc'", "abc"),
        ("'800'", "800"),
        ("None", None),
        ("nan", math.nan),
        ("inf", math.inf),
        ("True", True),
        ("1j", 1j),
        ("[800]", [800.0]),
    ]
    for arg in ("fx", "fy", "cx", "cy"):
        for text, v in bad_numbers:
            if arg in ("cx", "cy") and text == "None":
                continue
            kw = {**good, arg: v}
            add("Camera", arg, text, lambda kw=kw: Camera(**kw), issue=text == "'800'" and arg == "fx")
        if arg in ("fx", "fy"):
            for text, v in (("0", 0.0), ("-800", -800.0)):
                kw = {**good, arg: v}
                add("Camera", arg, text, lambda kw=kw: Camera(**kw))
    for arg in ("width", "height"):
        for text, v in [
            ("'abc'", "abc"),
            ("'1024'", "1024"),
            ("None", None),
            ("nan", math.nan),
            ("inf", math.inf),
            ("True", True),
            ("0", 0),
            ("-5", -5),
            ("1.5", 1.5),
            ("1j", 1j),
        ]:
            kw = {**good, arg: v}
            add(
                "Camera",
                arg,
                text,
                lambda kw=kw: Camera(**kw),
                issue=arg == "width" and text in ("'abc'", "None", "nan", "inf", "True"),
                names=("width, height",) if text == "None" else (),
            )
    for text, v in (("0", 0.0), ("180", 180.0), ("-1", -1.0), ("nan", math.nan), ("'50'", "50"), ("None", None)):
        add("Camera.from_fov", "fov_y_deg", text, lambda v=v: Camera.from_fov(v, 1024, 768))
    for arg, pos in (("width", 1), ("height", 2)):
        for text, v in (("'768'", "768"), ("0", 0), ("-1", -1), ("None", None), ("nan", math.nan), ("2.5", 2.5)):
            args: list[Any] = [50.0, 1024, 768]
            args[pos] = v
            add(
                "Camera.from_fov",
                arg,
                text,
                lambda args=tuple(args): Camera.from_fov(*args),
                issue=arg == "height" and text in ("'768'", "0"),
            )
    for text, v in (
        ("(3, 2)", np.ones((3, 2))),
        ("(3,)", np.ones(3)),
        ("NaN", np.array([[0.0, 0.0, math.nan]])),
        ("inf", np.array([[0.0, math.inf, 0.5]])),
        ("behind", np.array([[0.0, 0.0, -0.5]])),
        ("'abc'", "abc"),
        ("complex", np.array([[0.0, 0.0, 0.5 + 1j]])),
    ):
        add("Camera.project", "points", text, lambda v=v: camera.project(v))
    for text, v in (("(3,)", np.ones(3)), ("NaN", np.array([[math.nan, 1.0]])), ("'abc'", "abc")):
        add("Camera.interaction_matrix", "pixels", text, lambda v=v: camera.interaction_matrix(v, 0.5))
    for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("(2,)", np.ones(2))):
        add("Camera.interaction_matrix", "depths", text, lambda v=v: camera.interaction_matrix(pixels, v))

    # -- Bounds --------------------------------------------------------------------------------
    lo, hi = np.full(n, -0.01), np.full(n, 0.01)
    for text, kw in (
        ("lb > ub", {"lb": hi, "ub": lo}),
        ("NaN", {"lb": np.full(n, math.nan), "ub": hi}),
        ("lb = +inf", {"lb": np.full(n, math.inf), "ub": np.full(n, math.inf)}),
        ("(n+1,)", {"lb": lo, "ub": np.full(n + 1, 0.01)}),
        ("'abc'", {"lb": "abc", "ub": hi}),
        ("complex", {"lb": lo + 1j, "ub": hi}),
        ("None", {"lb": None, "ub": hi}),
        ("(n, 1)", {"lb": lo[:, None], "ub": hi}),
    ):
        arg = "ub" if text == "(n+1,)" else "lb"
        add("Bounds", arg, text, lambda kw=kw: Bounds(kw["lb"], kw["ub"]), names=("lb, ub",))
    add("Bounds", "previous", "NaN", lambda: Bounds(lo, hi, previous=np.full(n, math.nan)))
    add("Bounds", "velocity_ub", "(2,)", lambda: Bounds(lo, hi, velocity_ub=np.ones(2)))
    add(
        "Bounds",
        "acceleration_lb",
        "> acceleration_ub",
        lambda: Bounds(lo, hi, acceleration_lb=hi, acceleration_ub=lo),
        names=("acceleration_lb, acceleration_ub",),
    )

    # -- solvers -------------------------------------------------------------------------------
    for text, v in (("'nope'", "nope"), ("123", 123), ("None", None), ("object()", object())):
        add("QP", "backend", text, lambda v=v: QP(v))
    for arg in ("regularization", "tolerance"):
        for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc"), ("None", None)):
            add("QP", arg, text, lambda arg=arg, v=v: QP("daqp", **{arg: v}))
    add(
        "QP",
        "solver_regularization",
        "< regularization",
        lambda: QP("daqp", regularization=1e-6, solver_regularization=1e-9),
    )
    add("QP", "solver_regularization", "nan", lambda: QP("daqp", solver_regularization=math.nan))
    for text, v in (("'bad'", "bad"), ("None", None), ("1", 1)):
        add("PseudoInverse", "saturation", text, lambda v=v: PseudoInverse(v))
    for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc")):
        add("PseudoInverse", "truncation", text, lambda v=v: PseudoInverse("clip", truncation=v))
    for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc"), ("None", None)):
        add("DampedLeastSquares", "damping", text, lambda v=v: DampedLeastSquares(v))
    solvers: dict[str, Callable[[], Any]] = {
        "QP(daqp)": lambda: QP("daqp"),
        "PseudoInverse": lambda: PseudoInverse("scale"),
        "DampedLeastSquares": lambda: DampedLeastSquares(10.0),
    }
    for sname, make in solvers.items():
        entry = f"{sname}.solve"

        def solve(make: Callable[[], Any] = make, **kw: Any) -> Any:
            args = {"Z": Z, "dU": dU, "bounds": box, **kw}
            extra = {k: args.pop(k) for k in ("constraints", "terms", "deadline") if k in args}
            return make().solve(args["Z"], args["dU"], args["bounds"], **extra)

        for text, v in (
            ("NaN", np.where(np.eye(6, n) > 0, math.nan, Z)),
            ("inf", np.full((6, n), math.inf)),
            ("(7,)", np.ones(n)),
            ("(0, 7)", np.zeros((0, n))),
            ("'abc'", "abc"),
            ("complex", Z + 1j),
            ("None", None),
        ):
            add(entry, "Z", text, lambda solve=solve, v=v: solve(Z=v))
        for text, v in (
            ("(4,)", np.ones(4)),
            ("NaN", np.full(6, math.nan)),
            ("inf", np.full(6, math.inf)),
            ("None", None),
        ):
            add(entry, "dU", text, lambda solve=solve, v=v: solve(dU=v))
        for text, v in (("n - 1 joints", Bounds(lo[:-1], hi[:-1])), ("None", None), ("a tuple", (lo, hi))):
            add(entry, "bounds", text, lambda solve=solve, v=v: solve(bounds=v))
        for text, v in (
            ("a LinearInequality", LinearInequality(np.ones((1, n)), np.ones(1))),
            ("G (1, n+1)", [LinearInequality(np.ones((1, n + 1)), np.ones(1))]),
            ("h NaN", [LinearInequality(np.ones((1, n)), np.full(1, math.nan))]),
            ("soft weight 0", [LinearInequality(np.ones((1, n)), np.ones(1), True, 0.0)]),
            ("not rows", [object()]),
        ):
            add(entry, "constraints", text, lambda solve=solve, v=v: solve(constraints=v))
        for text, v in (
            ("P not PSD", [QuadraticTerm(-np.eye(n), np.zeros(n))]),
            ("P asymmetric", [QuadraticTerm(np.triu(np.ones((n, n))), np.zeros(n))]),
            ("P (3,)", [QuadraticTerm(np.ones(3), np.zeros(n))]),
            ("r NaN", [QuadraticTerm(np.ones(n), np.full(n, math.nan))]),
            ("a QuadraticTerm", QuadraticTerm(np.ones(n), np.zeros(n))),
        ):
            add(entry, "terms", text, lambda solve=solve, v=v: solve(terms=v))
        for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc")):
            add(entry, "deadline", text, lambda solve=solve, v=v: solve(deadline=v))

    # -- limits and terms ----------------------------------------------------------------------
    for text, v in (("0", 0.0), ("2", 2.0), ("nan", math.nan), ("'abc'", "abc")):
        add("VelocityLimit", "scale", text, lambda v=v: VelocityLimit(scale=v))
        add("AccelerationLimit", "scale", text, lambda v=v: AccelerationLimit(scale=v))
        add("PositionLimit", "deceleration", text, lambda v=v: PositionLimit(braking=True, deceleration=v))
        add("FieldOfView", "deceleration", text, lambda v=v: FieldOfView(braking=True, deceleration=v))
    for text, kw in (
        ("influence <= safety", {"influence": 0.05, "safety": 0.1}),
        ("safety -1", {"safety": -1.0}),
        ("gain 0", {"gain": 0.0}),
        ("influence nan", {"influence": math.nan}),
        ("influence 'abc'", {"influence": "abc"}),
    ):
        arg = next(iter(kw))
        add("JointDamper", arg, text, lambda kw=kw: JointDamper(**kw))
    for text, kw in (
        ("margin -1", {"margin": -1.0}),
        ("margin nan", {"margin": math.nan}),
        ("weight 0", {"weight": 0.0}),
    ):
        arg = next(iter(kw))
        add("FieldOfView", arg, text, lambda kw=kw: FieldOfView(**kw))
    for text, kw in (
        ("weight -1", {"weight": -1.0}),
        ("rate 0", {"rate": 0.0}),
        ("rate nan", {"rate": math.nan}),
        ("space yes", {"space": "yes"}),
    ):
        arg = next(iter(kw))
        add("Posture", arg, text, lambda kw=kw: Posture(**kw))

    # -- ImageServo ----------------------------------------------------------------------------
    def servo(**kw: Any) -> Any:
        args = {"robot": robot, "camera": camera, "solver": QP("daqp"), "target": target, **kw}
        return ImageServo(args.pop("robot"), args.pop("camera"), args.pop("solver"), **args)

    add("ImageServo", "robot", "None", lambda: servo(robot=None), issue=True)
    add("ImageServo", "camera", "None", lambda: servo(camera=None), issue=True)
    add("ImageServo", "solver", "None", lambda: servo(solver=None), issue=True)
    add("ImageServo", "solver", "object()", lambda: servo(solver=object()))
    for text, v in (
        ("(3,)", np.ones(3)),
        ("(0, 2)", np.zeros((0, 2))),
        ("NaN", np.full((3, 2), math.nan)),
        ("'abc'", "abc"),
    ):
        add("ImageServo", "target", text, lambda v=v: servo(target=v))
    for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc")):
        add("ImageServo", "gain", text, lambda v=v: servo(gain=v))
    for text, v in (("0", 0.0), ("-1", -1.0), ("nan", math.nan), ("'abc'", "abc"), ("None", None)):
        add("ImageServo", "depth", text, lambda v=v: servo(depth=v))
    for text, v in (
        ("a Limit", VelocityLimit()),
        ("[object()]", [object()]),
        ("FieldOfView(margin=500)", [FieldOfView(margin=500.0)]),
    ):
        add("ImageServo", "limits", text, lambda v=v: servo(limits=v), names=("margin",))
    add("ImageServo", "interaction", "'bad'", lambda: servo(interaction="bad"))
    add("ImageServo", "target_depth", "missing", lambda: servo(interaction="desired"))
    add("ImageServo", "terms", "[object()]", lambda: servo(terms=[object()]))

    s = servo()
    strue = servo(depth="true")

    def step(sv: Any = s, **kw: Any) -> Any:
        args = {"q": home, "pixels": pixels, "dt": 0.01, **kw}
        return sv.step(args.pop("q"), args.pop("pixels"), **args)

    for text, v in (
        ("(6,)", home[:-1]),
        ("NaN", np.full(robot.nq, math.nan)),
        ("complex", home + 1j),
        ("'abc'", "abc"),
        ("None", None),
    ):
        add("ImageServo.step", "q", text, lambda v=v: step(q=v), issue=text == "complex")
    for text, v in (
        ("(3,)", np.ones(3)),
        ("inf", np.full((3, 2), math.inf)),
        ("1e200", np.array([[1e200, 380.0], [540.0, 380.0], [500.0, 420.0]])),
        ("'abc'", "abc"),
        ("complex", pixels + 1j),
    ):
        add("ImageServo.step", "pixels", text, lambda v=v: step(pixels=v), issue=text == "1e200")
    for text, kw in (
        ("dt 0", {"dt": 0.0}),
        ("dt -1", {"dt": -1.0}),
        ("dt nan", {"dt": math.nan}),
        ("dt 'abc'", {"dt": "abc"}),
        ("tau -1", {"tau": -1.0}),
        ("tau >= dt", {"tau": 0.02}),
    ):
        arg = next(iter(kw))
        add("ImageServo.step", arg, text, lambda kw=kw: step(**kw), names=("dt, tau",))
    for text, v in (
        ("missing", None),
        ("0", np.zeros(3)),
        ("-1", -np.ones(3)),
        ("NaN", np.full(3, math.nan)),
        ("1e-300", np.full(3, 1e-300)),
    ):
        add("ImageServo.step", "depths", text, lambda v=v: step(strue, depths=v), issue=text == "1e-300")
    for text, v in (("(6, 6)", np.ones((6, 6))), ("NaN", np.full((6, n), math.nan))):
        add("ImageServo.step", "jacobian", text, lambda v=v: step(jacobian=v))
    for text, v in (("(2, 2)", np.ones((2, 2))), ("NaN", np.full((3, 2), math.nan))):
        add("ImageServo.step", "feedforward", text, lambda v=v: step(feedforward=v))
    for text, v in (("(3,)", np.ones(3)), ("NaN", np.full(n, math.nan))):
        add("ImageServo.step", "v_prev", text, lambda v=v: step(v_prev=v))
    for text, v in (("0", 0.0), ("-1", -1.0), ("'abc'", "abc")):
        add("ImageServo.step", "deadline", text, lambda v=v: step(deadline=v))
    for text, kw in (("q (6,)", {"q": home[:-1]}), ("dt 0", {"dt": 0.0})):
        arg = next(iter(kw))
        add("ImageServo.brake", arg, text, lambda kw=kw: s.brake(kw.get("q", home), dt=kw.get("dt", 0.01)))

    # -- simulate ------------------------------------------------------------------------------
    def sim(**kw: Any) -> Any:
        args = {"robot": robot, "camera": camera, "sequence": "fast", "points": 3, "solver": QP("daqp"), "dt": 0.01}
        args.update(kw)
        args.setdefault("max_steps", 2)
        return simulate(args.pop("robot"), args.pop("camera"), args.pop("sequence"), args.pop("points"), **args)

    add("simulate", "robot", "None", lambda: sim(robot=None), issue=True)
    add("simulate", "camera", "None", lambda: sim(camera=None), issue=True)
    add("simulate", "solver", "None", lambda: sim(solver=None), issue=True)
    add("simulate", "measurement", "object()", lambda: sim(measurement=object()), issue=True)
    add("simulate", "feedforward", "object()", lambda: sim(feedforward=object()))
    for text, v in (
        ("'abc'", "abc"),
        ("nan", math.nan),
        ("inf", math.inf),
        ("0", 0),
        ("-1", -1),
        ("1.5", 1.5),
        ("True", True),
    ):
        add("simulate", "max_steps", text, lambda v=v: sim(max_steps=v), issue=text in ("'abc'", "nan", "inf"))
    for text, v in (("'nope'", "nope"), ("123", 123), ("(3, 3)", np.eye(3)), ("not rigid", np.full((2, 4, 4), 2.0))):
        add("simulate", "sequence", text, lambda v=v: sim(sequence=v))
    for text, v in (("2", 2), ("'abc'", "abc"), ("(3, 2)", np.ones((3, 2)))):
        add("simulate", "points", text, lambda v=v: sim(points=v))
    for text, kw in (
        ("dt 0", {"dt": 0.0}),
        ("dt nan", {"dt": math.nan}),
        ("tau 'bad'", {"tau": "bad"}),
        ("tau -1", {"tau": -1.0}),
    ):
        arg = next(iter(kw))
        add("simulate", arg, text, lambda kw=kw: sim(**kw), names=("dt, tau",))
    add("simulate", "gain", "0", lambda: sim(gain=0.0))
    add("simulate", "depth", "0", lambda: sim(depth=0.0))
    add("simulate", "q0", "(6,)", lambda: sim(q0=home[:-1]))
    add("simulate", "q0", "outside the limits", lambda: sim(q0=np.asarray(robot.q_max) + 1.0))
    add("simulate", "target", "(2, 2)", lambda: sim(target=np.ones((2, 2))))
    add("simulate", "deadline", "-1", lambda: sim(deadline=-1.0))

    # -- sequences, points, timing, contexts ---------------------------------------------------
    tmp = Path(tempfile.mkdtemp(prefix="qpservo-fuzz-"))
    bad_file = tmp / "bad.txt"
    bad_file.write_text("1 2 3\nnot numbers\n")
    for text, v in (
        ("123", 123),
        ("None", None),
        ("missing file", str(tmp / "missing.txt")),
        ("malformed file", str(bad_file)),
    ):
        add(
            "load_sequence",
            "sequence",
            text,
            lambda v=v: load_sequence(v),
            issue=text in ("123", "None", "missing file"),
            names=(str(bad_file),),
        )
    for text, v in (("2", 2), ("'abc'", "abc"), ("(2, 2)", np.ones((2, 2))), ("None", None)):
        add("marker_points", "points", text, lambda v=v: marker_points(v))
    for text, kw in (("dt 0", {"dt": 0.0}), ("tau -1", {"tau": -1.0}), ("dt 'abc'", {"dt": "abc"})):
        arg = next(iter(kw))
        add(
            "motion_time",
            arg,
            text,
            lambda kw=kw: motion_time(kw.get("dt", 0.01), kw.get("tau", 0.0)),
            names=("dt, tau",),
        )
        add(
            "joint_step_bounds",
            arg,
            text,
            lambda kw=kw: joint_step_bounds(robot, home, dt=kw.get("dt", 0.01), tau=kw.get("tau", 0.0)),
            names=("dt, tau",),
        )
    add("joint_step_bounds", "q", "(6,)", lambda: joint_step_bounds(robot, home[:-1], dt=0.01))
    add("make_context", "v_prev", "(3,)", lambda: make_context(robot, home, dt=0.01, v_prev=np.ones(3)))
    add("make_context", "Z", "(5, 7)", lambda: make_context(robot, home, dt=0.01, pixels=pixels, Z=np.ones((5, n))))
    for text, v in (("None", None), ("-1", -1.0), ("nan", math.nan)):
        arg = "camera" if text == "None" else "margin"
        add(
            "ProjectedPoints",
            arg,
            text,
            lambda v=v, arg=arg: ProjectedPoints(
                camera if arg == "margin" else v, **({"margin": v} if arg == "margin" else {})
            ),
        )

    # -- vision --------------------------------------------------------------------------------
    from benchmarks.vision import EYE, FACING
    from qpservo.vision import MarkerTracker, detect_marker1, refit_marker1, render_view
    from qpservo.vision.loop import VisionMeasurement

    T = np.eye(4)
    T[:3, :3] = FACING
    T[:3, 3] = (0.0, 0.0, 0.6)
    image = render_view(camera, EYE, T)
    for text, v in (("float image", image.astype(float)), ("(H, W)", image[:, :, 0]), ("None", None), ("'abc'", "abc")):
        add("detect_marker1", "image", text, lambda v=v: detect_marker1(v))
    for text, v in (("'10'", "10"), ("None", None), ("nan", math.nan), ("1", 1.0)):
        add(
            "detect_marker1",
            "min_radius",
            text,
            lambda v=v: detect_marker1(image, min_radius=v),
            issue=text in ("'10'", "None"),
        )
    for text, v in (("'10'", "10"), ("nan", math.nan), ("-1", -1.0), ("None", None)):
        add(
            "detect_marker1",
            "min_contrast",
            text,
            lambda v=v: detect_marker1(image, min_contrast=v),
            issue=text in ("'10'", "nan"),
        )
    for text, v in (("3", 3), ("'4'", "4")):
        add("detect_marker1", "downsample", text, lambda v=v: detect_marker1(image, downsample=v))
    for text, v in (("(1, 2)", (1, 2)), ("negative size", (0, 0, -5, -5)), ("'abc'", "abc")):
        add("detect_marker1", "roi", text, lambda v=v: detect_marker1(image, roi=v))
    for text, v in (("'0.5'", "0.5"), ("-1", -1.0), ("nan", math.nan), ("None", None)):
        add("MarkerTracker", "margin", text, lambda v=v: MarkerTracker(margin=v), issue=text == "'0.5'")
    for text, v in (("'10'", "10"), ("nan", math.nan)):
        add("MarkerTracker", "min_radius", text, lambda v=v: MarkerTracker(min_radius=v).update(image))
    add(
        "refit_marker1",
        "centres",
        "(3, 2)",
        lambda: refit_marker1(image, np.ones((3, 2)), np.ones((4, 2))),
        names=("centres, axes",),
    )
    for text, v in (("-1", -1.0), ("nan", math.nan)):
        add(
            "render_view",
            "blur_sigma",
            text,
            lambda v=v: render_view(camera, EYE, T, blur_sigma=v),
            names=("blur_sigma, noise_std",),
        )
        add(
            "render_view",
            "noise_std",
            text,
            lambda v=v: render_view(camera, EYE, T, noise_std=v),
            names=("blur_sigma, noise_std",),
        )
    add("render_view", "marker_pose", "not rigid", lambda: render_view(camera, EYE, np.full((4, 4), 2.0)))
    add(
        "render_view",
        "texture",
        "(10, 10, 3)",
        lambda: render_view(camera, EYE, T, texture=np.zeros((10, 10, 3), np.uint8)),
    )
    add("render_view", "background", "(1, 2)", lambda: render_view(camera, EYE, T, background=(1, 2)))
    add("VisionMeasurement", "policy", "'bad'", lambda: VisionMeasurement(camera, policy="bad"))
    add("VisionMeasurement", "marker", "'bad'", lambda: VisionMeasurement(camera, marker="bad"))
    add(
        "Robot.from_urdf",
        "path",
        "missing file",
        lambda: type(robot).from_urdf(str(tmp / "missing.urdf"), camera_frame="camera"),
    )
    add("Robot.check_q", "q", "(6,)", lambda: robot.check_q(home[:-1]))
    add("Robot.check_q", "q", "'abc'", lambda: robot.check_q("abc"))
    return cases


def run_catalogue() -> dict[str, Any]:
    """Run every case of `catalogue`.

    Returns
    -------
    dict
        ``cases``: each case's entry, argument, value, outcome, exception type and message;
        ``counts`` by outcome; ``issue_counts`` for the items of issue 13.
    """
    out = []
    counts: Counter[str] = Counter()
    issue_counts: Counter[str] = Counter()
    for case in catalogue():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                case.call()
            except QpservoError as exc:
                outcome = "typed, named" if _named(str(exc), case) else "typed, not named"
                etype, message = type(exc).__name__, str(exc)
            except Exception as exc:  # the outcome this catalogue looks for
                outcome, etype, message = "untyped", type(exc).__name__, str(exc)
            else:
                outcome, etype, message = "accepted", "", ""
        qp_warnings = [
            f"{w.category.__name__}: {w.message}"
            for w in caught
            if issubclass(w.category, RuntimeWarning) and "/qpservo/" in str(w.filename).replace("\\", "/")
        ]
        if case.entry == "load_sequence" and case.value == "missing file" and etype:
            # The catalogue asks for a qpservo error that is also a FileNotFoundError.
            from qpservo.errors import MissingFileError

            if etype != MissingFileError.__name__ or not issubclass(MissingFileError, FileNotFoundError):
                outcome = "typed, not a FileNotFoundError" if outcome.startswith("typed") else outcome
        counts[outcome] += 1
        if case.issue:
            issue_counts[outcome] += 1
        out.append(
            {
                "entry": case.entry,
                "argument": case.argument,
                "value": case.value,
                "issue": case.issue,
                "outcome": outcome,
                "error": etype,
                "message": message[:200],
                "warnings": qp_warnings[:2],
            }
        )
    return {"cases": out, "counts": dict(counts), "issue_counts": dict(issue_counts), "total": len(out)}
