"""Tests of the standard IBVS cases (benchmarks/cases.py) against figures computed here.

The references are independent of qpservo's servo: the point interaction matrix typed from its
formula, numpy's pseudo-inverse, scipy's matrix exponential for the camera's motion, closed-form
retreat speeds derived from the cases' symmetry, and goal poses derived from the cases' statements.
"""

from __future__ import annotations

import math
from importlib.resources import as_file, files
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from benchmarks import cases as bc
from qpservo import Camera, ImageServo
from qpservo.errors import DepthError, QpservoError, ShapeError
from qpservo.models import free_camera, pa10
from qpservo.robot import Robot
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse

CASES = {c.name: c for c in bc.visp_cases(steps=150) + bc.rvc_cases(steps=200)}
CLASSIC, QP_FREE, SCALED_BOX, QP_BOX = bc.CONTROLLERS


def interaction(x: np.ndarray, z: np.ndarray, fx: float = 1.0, fy: float = 1.0) -> np.ndarray:
    """The point-feature interaction matrix (Chaumette & Hutchinson 2006, eq. 11) in pixel units.

    ``x`` (N, 2) normalised coordinates, ``z`` (N,) depths [m]; rows u1, v1, u2, ...
    """
    rows = []
    for (u, v), d in zip(x, z, strict=True):
        rows.append([-1 / d, 0.0, u / d, u * v, -(1 + u * u), v])
        rows.append([0.0, -1 / d, v / d, 1 + v * v, -u * v, -u])
    L = np.array(rows)
    L[0::2] *= fx
    L[1::2] *= fy
    return L


def twist_matrix(xi: np.ndarray) -> np.ndarray:
    v, w = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    M[:3, 3] = v
    return M


def project(T: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates and depths of world points seen from world-from-camera ``T``."""
    pc = (np.linalg.inv(T) @ np.c_[points, np.ones(len(points))].T).T[:, :3]
    return pc[:, :2] / pc[:, 2:3], pc[:, 2]


# ----------------------------------------------------------------------------- the cases as stated


def test_visp_case_is_as_stated() -> None:
    case = CASES["visp-general-current"]
    # cdMo: 0.75 m in front, no rotation: the camera at z = −0.75 in the object (= world) frame
    np.testing.assert_allclose(
        case.goal, np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.75], [0, 0, 0, 1.0]]), atol=1e-15
    )
    np.testing.assert_allclose(
        case.target,
        [[-0.1 / 0.75, -0.1 / 0.75], [0.1 / 0.75, -0.1 / 0.75], [0.1 / 0.75, 0.1 / 0.75], [-0.1 / 0.75, 0.1 / 0.75]],
    )
    # the start is cMo⁻¹ with cMo = (0.15, −0.1, 1), θu = (10°, −10°, 50°): rotation angle √(10²+10²+50²)°
    cMo = np.linalg.inv(case.start)
    np.testing.assert_allclose(cMo[:3, 3], [0.15, -0.1, 1.0], atol=1e-12)
    angle = math.degrees(math.acos((np.trace(cMo[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(math.sqrt(10**2 + 10**2 + 50**2), abs=1e-9)
    assert case.gain == pytest.approx(0.5 * 0.04)


def test_rvc_goal_is_where_the_points_project_onto_the_desired_pixels() -> None:
    case = CASES["rvc-exact"]
    x, z = project(case.goal, case.points)
    np.testing.assert_allclose(800.0 * x + 500.0, case.target, atol=1e-9)
    np.testing.assert_allclose(z, 1.0)  # 200 px for 0.25 m at f = 800 px: 1 m
    np.testing.assert_allclose(case.target, [[300, 300], [300, 700], [700, 700], [700, 300]])


# ----------------------------------------------------------------------------- conventions


@pytest.mark.parametrize("choice", ["current", "desired", "mean"])
def test_one_step_is_visps_control_law(choice: str) -> None:
    """qpservo's step is ViSP's v = −λ L⁺ (s − s*) for Ts, applied as wMc ← wMc · exp(v Ts), with L
    of the current features (CURRENT), of the desired ones at Z* (DESIRED), or their mean (MEAN)."""
    case = CASES[f"visp-general-{choice}"]
    result = bc.run_case(case, CLASSIC, steps=2)
    s, z = project(case.start, case.points)
    s_star, z_star = project(case.goal, case.points)
    L_current, L_desired = interaction(s, z), interaction(s_star, z_star)
    L = {"current": L_current, "desired": L_desired, "mean": 0.5 * (L_current + L_desired)}[choice]
    v = -0.5 * np.linalg.pinv(L) @ (s - s_star).ravel()  # [m/s, rad/s]
    np.testing.assert_allclose(result.trace.dq[0], v * 0.04, atol=1e-12)
    np.testing.assert_allclose(result.poses[1], case.start @ expm(twist_matrix(v * 0.04)), atol=1e-12)


def test_one_step_is_corkes_law_in_pixels() -> None:
    """RVC: v = −λ J⁺ (p − p*) with J the pixel-unit interaction matrix at the true depths, λ = 0.08."""
    case = CASES["rvc-exact"]
    result = bc.run_case(case, CLASSIC, steps=1)
    x, z = project(case.start, case.points)
    e = (800.0 * x + 500.0 - case.target).ravel()
    v = -0.08 * np.linalg.pinv(interaction(x, z, 800.0, 800.0)) @ e
    np.testing.assert_allclose(result.trace.dq[0], v, atol=1e-10)
    np.testing.assert_allclose(result.errors[0], np.linalg.norm(e), rtol=1e-12)


def test_the_unbounded_qp_takes_the_classic_steps() -> None:
    case = bc.visp_cases(steps=300)[0]
    classic, qp = bc.run_case(case, CLASSIC), bc.run_case(case, QP_FREE)
    np.testing.assert_allclose(qp.poses, classic.poses, atol=1e-9)


# ----------------------------------------------------------------------------- behaviour


@pytest.mark.parametrize("controller", [CLASSIC, QP_FREE])
@pytest.mark.parametrize("choice", ["current", "desired", "mean"])
def test_visp_general_case_converges_to_cdmo(controller: bc.Controller, choice: str) -> None:
    case = bc.visp_cases(steps=600)[["current", "desired", "mean"].index(choice)]
    result = bc.run_case(case, controller)
    assert result.verdict == "converges"
    final = result.poses[-1]
    cMo_final = np.linalg.inv(final)
    np.testing.assert_allclose(cMo_final[:3, 3], [0.0, 0.0, 0.75], atol=1e-3)
    np.testing.assert_allclose(cMo_final[:3, :3], np.eye(3), atol=1e-4)
    # ViSP's own 150 iterations leave part of the error: e^(−λ·6 s) ≈ 5 % of it, more than the tolerance
    e = result.errors
    assert e[0] > e[150] > 1e-3 * e[0]


def retreat_recurrence(z0: float, z_star: float, gain: float, steps: int) -> np.ndarray:
    """Depths of the 180° retreat: with s = −(Z*/Z) s*, L⁺ e = (Z + Z²/Z*) e_z, so Z ← Z + λ (Z + Z²/Z*)."""
    out = [z0]
    for _ in range(steps):
        z = out[-1]
        out.append(z + gain * (z + z * z / z_star))
    return np.array(out)


@pytest.mark.parametrize("name", ["visp-rot180-current", "rvc-rzpi"])
def test_half_turn_with_the_classic_law_retreats_along_the_optical_axis(name: str) -> None:
    case = CASES[name]
    # a few steps: rounding breaks the symmetry at a rate that grows with the distance
    result = bc.run_case(case, CLASSIC, steps=4)
    z0 = project(case.start, case.points)[1][0]
    z_star = project(case.goal, case.points)[1][0]
    depths = retreat_recurrence(z0, z_star, case.gain, 4)
    for k in range(5):
        T = result.poses[k]
        np.testing.assert_allclose(T[:3, :3], case.start[:3, :3], atol=1e-9)  # it never turns
        np.testing.assert_allclose(T[:2, 3], case.start[:2, 3], atol=1e-9)  # nor moves sideways
        np.testing.assert_allclose(project(T, case.points)[1], depths[k], rtol=1e-9)  # it backs away
    # dq is a pure translation along −z of the camera's own frame
    np.testing.assert_allclose(result.trace.dq[:, [0, 1, 3, 4, 5]], 0.0, atol=1e-9)
    assert (result.trace.dq[:, 2] < 0).all()


def test_half_turn_retreat_diverges() -> None:
    result = bc.run_case(CASES["visp-rot180-current"], CLASSIC)
    assert result.verdict.startswith("diverges") and "retreat" in result.verdict
    assert result.distance.max() > 1e3


def test_quarter_turn_mean_is_a_pure_rotation() -> None:
    case = bc.visp_cases(steps=600)[5]
    assert case.name == "visp-rot90-mean"
    result = bc.run_case(case, CLASSIC)
    np.testing.assert_allclose(result.trace.dq[:, :3], 0.0, atol=1e-12)
    assert result.verdict == "converges"
    assert bc.pose_error(result.poses[-1], case.goal)[1] < 1e-3  # [deg]


def test_quarter_turn_current_backs_away_and_desired_moves_forward() -> None:
    current = bc.run_case(CASES["visp-rot90-current"], CLASSIC)
    desired = bc.run_case(CASES["visp-rot90-desired"], CLASSIC)
    assert current.distance.max() > 0.75 + 0.1
    assert current.distance.min() == pytest.approx(0.75, abs=1e-2)
    assert desired.distance.min() < 0.75 - 0.1
    assert desired.distance.max() == pytest.approx(0.75, abs=1e-2)


@pytest.mark.parametrize("name", ["rvc-exact", "rvc-z1", "rvc-z10", "rvc-estimated", "rvc-rz2"])
def test_rvc_cases_converge_to_the_goal(name: str) -> None:
    case = next(c for c in bc.rvc_cases(steps=300) if c.name == name)
    result = bc.run_case(case, CLASSIC)
    assert result.converged is not None
    assert result.errors[result.converged] < 0.5 <= result.errors[result.converged - 1]
    t_err, r_err = bc.pose_error(result.poses[-1], bc.trans(0.0, 0.0, 2.0))
    assert t_err < 1e-4 and r_err < 1e-3


# ----------------------------------------------------------------------------- the bounded variants


@pytest.mark.parametrize("name", ["visp-general-current", "visp-rot90-current", "rvc-exact"])
def test_bounded_steps_stay_in_the_box_and_the_qp_does_no_worse(name: str) -> None:
    case = CASES[name]
    scaled = bc.run_case(case, SCALED_BOX, steps=1)
    qp = bc.run_case(case, QP_BOX, steps=1)
    box = np.array(bc.BOX[case.family]) * case.dt
    for r in (scaled, qp):
        assert (np.abs(r.trace.dq[0]) <= box * (1 + 1e-12)).all()
    # the same state, the same problem: the QP's task error is at most the scaled step's
    x, z = project(case.start, case.points)
    f = case.camera.fx
    s = f * x + case.camera.cx
    L = interaction(x, z, f, f)
    dU = case.gain * (case.target - s).ravel()
    cost_qp = np.linalg.norm(L @ qp.trace.dq[0] - dU)
    cost_scaled = np.linalg.norm(L @ scaled.trace.dq[0] - dU)
    assert cost_qp <= cost_scaled + 1e-12
    assert cost_qp < 0.9 * cost_scaled  # the box binds: here the QP is strictly better
    # the scaled step keeps the classic direction
    classic = bc.run_case(case, CLASSIC, steps=1).trace.dq[0]
    np.testing.assert_allclose(np.cross(scaled.trace.dq[0][:3], classic[:3]), 0.0, atol=1e-12)
    assert scaled.trace.dq[0] @ classic > 0


# ----------------------------------------------------------------------------- bad input


def ibvs_scene() -> tuple[Robot, np.ndarray, np.ndarray]:
    case = CASES["visp-general-current"]
    return free_camera(case.start), case.points, case.target


def test_target_of_the_wrong_shape_is_named() -> None:
    cam, points, target = ibvs_scene()
    with pytest.raises(ShapeError, match="target"):
        simulate(cam, Camera.normalized(), np.eye(4), points, solver=QP(), dt=0.04, target=target[:3], max_steps=2)
    with pytest.raises(ShapeError, match="target"):
        ImageServo(cam, Camera.normalized(), QP(), target=np.zeros((4, 3)))


def test_desired_interaction_without_target_depth_is_named() -> None:
    cam, points, target = ibvs_scene()
    with pytest.raises(DepthError, match="target_depth"):
        simulate(
            cam,
            Camera.normalized(),
            np.eye(4),
            points,
            solver=QP(),
            dt=0.04,
            target=target,
            interaction="desired",
            max_steps=2,
        )
    with pytest.raises(DepthError, match="target_depth"):
        ImageServo(cam, Camera.normalized(), QP(), target=target, interaction="mean")


def test_static_scene_with_points_behind_the_camera_is_named() -> None:
    start = np.eye(4)
    start[2, 3] = 0.75  # beyond the object plane, looking away from it
    cam = free_camera(start)
    with pytest.raises(QpservoError, match=r"sequence|points"):
        simulate(
            cam,
            Camera.normalized(),
            np.eye(4),
            bc.VISP_POINTS,
            solver=QP(),
            dt=0.04,
            target=CASES["visp-general-current"].target,
            depth="true",
            max_steps=3,
        )


def test_urdf_without_the_named_camera_frame_is_named() -> None:
    with as_file(files("qpservo") / "data" / "pa10.urdf") as urdf, pytest.raises(ShapeError, match="camera_frame"):
        Robot.from_urdf(urdf, camera_frame="no_such_frame")
    with pytest.raises(ShapeError, match="camera_frame"):
        Robot(pa10().model, camera_frame="lens")


# ----------------------------------------------------------------------------- the command


def test_quick_run_writes_the_tables_and_small_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert bc.main(["--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "results.md").read_text(encoding="utf-8")
    assert text == capsys.readouterr().out.rstrip("\n") + "\n"
    for name in bc.QUICK_CASES:
        short = name.removeprefix("visp-").removeprefix("rvc-")
        for c in bc.CONTROLLERS:
            assert f"| {short} | {c.name} |" in text
        png = tmp_path / f"{name}.png"
        assert 0 < png.stat().st_size < 150_000
    assert len((tmp_path / "results.csv").read_text().splitlines()) == 1 + 4 * len(bc.QUICK_CASES)


def test_classic_law_ignores_the_box() -> None:
    # pinv-none with a bounded camera still takes the unbounded step: the "+box" rows use pinv-scale
    case = CASES["rvc-exact"]
    bounded = free_camera(case.start, velocity_limits=bc.BOX["rvc"])
    trace = simulate(
        bounded,
        case.camera,
        np.eye(4),
        case.points,
        solver=PseudoInverse("none"),
        dt=case.dt,
        gain=case.gain,
        depth="true",
        target=case.target,
        max_steps=1,
    )
    assert np.abs(trace.dq[0]).max() > max(bc.BOX["rvc"])
