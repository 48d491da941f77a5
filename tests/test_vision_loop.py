"""Vision in the servo loop: render + detect as the measurement source."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo import QP, PseudoInverse, pa10, pa10_camera, simulate
from qpservo.errors import MarkerNotFound, RangeError, ShapeError
from qpservo.vision import marker1_circle_centres
from qpservo.vision.loop import VisionMeasurement

CIRCLES = marker1_circle_centres()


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
