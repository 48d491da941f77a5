"""Vision in the servo loop: render + detect as the measurement source."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo import QP, PseudoInverse, pa10, pa10_camera, simulate
from qpservo.errors import MarkerNotFound, RangeError, ShapeError
from qpservo.measurement import Measurement
from qpservo.sequences import load_sequence
from qpservo.vision import marker1_circle_centres
from qpservo.vision.loop import VisionMeasurement

CIRCLES = marker1_circle_centres()
#: The Home poses: world-from-optical-frame of the camera and world-from-Marker (docs/vision.md).
HOME_CAMERA = np.array(
    [[-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.31905], [0.0, -1.0, 0.0, 1.69359], [0.0, 0.0, 0.0, 1.0]]
)
HOME_MARKER = np.array(
    [[1.0, 0.0, 0.0, -0.0315], [0.0, 0.0, 1.0, -0.819], [0.0, -1.0, 0.0, 1.649], [0.0, 0.0, 0.0, 1.0]]
)


@pytest.mark.parametrize("solver", [PseudoInverse("scale"), QP("daqp")], ids=lambda s: s.name)
def test_vision_loop_tracks_like_the_projection_loop(solver: PseudoInverse | QP) -> None:
    robot, camera = pa10(), pa10_camera()
    vision = simulate(
        robot, camera, "slow", CIRCLES, solver=solver, dt=0.05, tau=0.025, measurement=VisionMeasurement(camera)
    )
    exact = simulate(robot, camera, "slow", CIRCLES, solver=solver, dt=0.05, tau=0.025)
    sv, se = vision.summary(), exact.summary()
    assert sv["lost_steps"] == 0
    assert abs(sv["max_error_after_start_px"] - se["max_error_after_start_px"]) <= 2.0
    assert abs(sv["rms_error_px"] - se["rms_error_px"]) <= 1.0
    assert sv["velocity_violations"] == 0


class _Flaky(VisionMeasurement):
    """Misses the detection on chosen calls (call 0 sets the target)."""

    def __init__(self, *args: object, misses: set[int], **kwargs: object) -> None:
        self._misses, self._calls = misses, -1
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def reset(self) -> None:
        super().reset()
        self._calls = -1
        if self._tracker is not None:
            real = self._tracker.update

            def update(image: np.ndarray) -> object:
                self._calls += 1
                if self._calls - 1 in self._misses:
                    raise MarkerNotFound("covered by a test")
                return real(image)

            self._tracker.update = update  # type: ignore[method-assign]


class _Recording(_Flaky):
    """Keeps every measurement it hands to the loop."""

    def reset(self) -> None:
        super().reset()
        self.seen: list[Measurement] = []

    def measure(self, camera_pose: np.ndarray, marker_pose: np.ndarray, points: np.ndarray) -> Measurement:
        m = super().measure(camera_pose, marker_pose, points)
        self.seen.append(m)
        return m


@pytest.mark.parametrize("policy", ["hold", "predict"])
def test_missed_detections_follow_the_policy(policy: str) -> None:
    robot, camera = pa10(), pa10_camera()
    source = _Flaky(camera, policy=policy, misses={10, 11, 12})  # type: ignore[arg-type]
    tr = simulate(robot, camera, "slow", CIRCLES, solver=QP("daqp"), dt=0.05, measurement=source, max_steps=40)
    assert tr.lost.sum() == 3 and tr.lost[10:13].all()
    assert tr.summary()["lost_steps"] == 3
    if policy == "hold":
        np.testing.assert_array_equal(tr.dq[10:13], 0.0)
        assert (tr.status[10:13] == "lost").all()
    else:
        assert (np.abs(tr.dq[10:13]).sum(axis=1) > 0).all()
        assert (tr.status[10:13] == "predicted").all()
    # Holding still for 3 steps lets the marker run ahead (about 4 steps of its motion); predicting does not.
    assert tr.summary()["max_error_after_start_px"] < (30 if policy == "hold" else 10)


def test_vision_needs_the_four_circles() -> None:
    robot, camera = pa10(), pa10_camera()
    with pytest.raises(ShapeError, match="4 circle"):
        simulate(robot, camera, "fast", 3, solver=QP("daqp"), dt=0.1, measurement=VisionMeasurement(camera))
    with pytest.raises(RangeError, match="policy"):
        VisionMeasurement(camera, policy="guess")  # type: ignore[arg-type]


def test_vision_loop_is_reproducible_with_modelled_tau() -> None:
    robot, camera = pa10(), pa10_camera()
    runs = [
        simulate(
            robot,
            camera,
            "fast",
            CIRCLES,
            solver=QP("daqp"),
            dt=0.1,
            tau=0.025,
            measurement=VisionMeasurement(camera, noise_std=3.0, seed=7),
        )
        for _ in range(2)
    ]
    assert np.array_equal(runs[0].q, runs[1].q)
    assert np.array_equal(runs[0].pixels, runs[1].pixels, equal_nan=True)


# --------------------------------------------------------------------------- issue 13: predictions


def test_a_prediction_reports_the_last_estimated_depths() -> None:
    """Defect 6: a predicted measurement had no depths, so depth="true" runs could not use it."""
    camera = pa10_camera()
    source = VisionMeasurement(camera, policy="predict", estimate_depth=True)
    seen = source.measure(HOME_CAMERA, HOME_MARKER, CIRCLES)
    assert seen.depths is not None and not seen.predicted
    np.testing.assert_allclose(seen.depths, 0.5, atol=0.01)  # the plate faces the camera 0.5 m away
    gone = HOME_MARKER.copy()
    gone[0, 3] += 5.0  # far out of view: the detection fails
    guess = source.measure(HOME_CAMERA, gone, CIRCLES)
    assert guess.predicted and guess.pixels is not None
    assert guess.depths is not None
    np.testing.assert_array_equal(guess.depths, seen.depths)


def test_predict_with_true_depth_through_simulate() -> None:
    """Defect 6 through the loop: depth="true" with predictions runs, and every prediction carries depths."""
    robot, camera = pa10(), pa10_camera()
    source = _Recording(camera, policy="predict", estimate_depth=True, misses={10, 11, 12})  # type: ignore[arg-type]
    tr = simulate(
        robot, camera, "slow", CIRCLES, solver=QP("daqp"), dt=0.05, depth="true", measurement=source, max_steps=30
    )
    assert (tr.status[10:13] == "predicted").all() and tr.lost.sum() == 3
    predicted = [m for m in source.seen if m.predicted]
    assert len(predicted) == 3 and all(m.depths is not None and m.depths.shape == (4,) for m in predicted)
    assert tr.summary()["max_error_after_start_px"] < 10


def _leaving_sequence() -> np.ndarray:
    """The slow sequence's first 12 poses, then the marker runs sideways at 3 m/s (15 cm a 50 ms step)
    and never comes back: the arm follows at its velocity limits, loses it at step 28 and stays blind."""
    start = load_sequence("slow")[:12]
    runs = np.repeat(start[-1:], 38, axis=0)
    runs[:, 0, 3] += 0.15 * np.arange(1, 39)
    return np.concatenate((start, runs))


@pytest.mark.parametrize("max_predicted", [5, 2, 50])
def test_prediction_is_bounded_when_the_marker_leaves(max_predicted: int) -> None:
    """Defect 7: the prediction extrapolated without limit (here 22 steps, 19 rad of joint travel while
    blind, predicted pixels at u = -943 px). Now at most ``max_predicted`` steps in a row are predicted,
    never outside the image (with 50 allowed, the image ends it after 7), and then the servo stops."""
    robot, camera = pa10(), pa10_camera()
    source = VisionMeasurement(camera, policy="predict", max_predicted=max_predicted)
    dt = 0.05
    tr = simulate(robot, camera, _leaving_sequence(), CIRCLES, solver=QP("daqp"), dt=dt, measurement=source)
    lost = np.flatnonzero(tr.lost)
    assert lost.size > 15 and lost[0] > 12 and (np.diff(lost) == 1).all()  # found, then lost for good
    predicted = tr.status == "predicted"
    n = int(predicted.sum())
    assert 1 <= n <= min(max_predicted, 10) and source.predictions == n
    assert predicted[lost[0] : lost[0] + n].all()  # one run, right after the loss
    assert camera.in_image(tr.pixels[predicted].reshape(-1, 2)).all()  # predicted pixels stay inside the image
    # joint travel while blind: no more than the predicted steps at full speed, then a standstill
    blind = float(np.abs(tr.dq[lost]).sum())
    assert blind <= n * float(np.sum(robot.v_max)) * dt + 1e-9, blind
    np.testing.assert_array_equal(tr.dq[lost[0] + n :], 0.0)
    assert (tr.status[lost[0] + n :] == "lost").all()


def test_prediction_resumes_after_a_new_detection() -> None:
    """After the bound, the measurement reports nothing until the marker is found; then it predicts again."""
    camera = pa10_camera()
    source = VisionMeasurement(camera, policy="predict", max_predicted=2)
    gone = HOME_MARKER.copy()
    gone[0, 3] += 5.0
    source.measure(HOME_CAMERA, HOME_MARKER, CIRCLES)
    kinds = [source.measure(HOME_CAMERA, gone, CIRCLES) for _ in range(4)]
    assert [m.predicted for m in kinds] == [True, True, False, False]
    assert kinds[2].pixels is None and "max_predicted" in kinds[2].reason
    assert kinds[3].pixels is None
    source.measure(HOME_CAMERA, HOME_MARKER, CIRCLES)
    assert source.measure(HOME_CAMERA, gone, CIRCLES).predicted
    assert VisionMeasurement(camera, policy="predict", max_predicted=0).max_predicted == 0


@pytest.mark.parametrize(
    "name",
    [
        "camera",
        "policy",
        "max_predicted",
        "tracking",
        "estimate_depth",
        "background",
        "blur_sigma",
        "noise_std",
        "seed",
        "marker",
        "aruco_id",
    ],
)
def test_a_vision_measurements_settings_are_fixed_once_built(name: str) -> None:
    """Review defect: they were plain attributes, taken unchecked. ``marker = "aruco"`` after
    construction kept rendering Marker1 (the texture is made when built) while detection looked for
    an ArUco marker, so every frame missed; ``policy = "guess"`` went unchecked."""
    vm = VisionMeasurement(pa10_camera())
    with pytest.raises(AttributeError, match=f"{name}: fixed when the VisionMeasurement is built"):
        setattr(vm, name, getattr(vm, name))
