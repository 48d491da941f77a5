"""Vision in the servo loop: render the camera's view, detect Marker1, hand the centres to the loop.

:class:`VisionMeasurement` is a measurement source for `qpservo.simulate`: each step it renders the
1024×768 view of the marker (the simulated camera; not timed), runs the detector (timed: with
``tau="measured"`` the detection time is part of the step's compute time τ) and returns the four
circle centres in the detector's order. Track ``points=marker1_circle_centres()`` (or ``4``) so the
loop's targets are these same features.

A missed detection never crashes the run. Two policies:

``"hold"``
    Report no measurement: the robot brakes (holds still with velocity and position limits only)
    this step and the trace counts it as lost.
``"predict"``
    Extrapolate the last measurement at the last measured image velocity, with the last estimated
    depths (``estimate_depth=True``); the loop acts on the prediction, and the trace still counts
    the step as lost. A prediction is bounded: at most ``max_predicted`` steps in a row (5 by
    default), and never outside the image. When either bound is reached the measurement reports no
    pixels, as with ``"hold"``, until the marker is detected again.

The trace's tracking error is taken from where the circles truly are (their exact image ellipse
centres, `projected_ellipse_centres`), so detection noise is neither hidden nor counted twice.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from .._validation import FixedSettings, FloatArray
from ..camera import Camera
from ..errors import MarkerNotFound, RangeError, ShapeError
from ..measurement import Measurement, marker_points_in_camera
from ._checks import camera_with_image, flag, real, whole
from .aruco import ArucoDetection, aruco_texture, detect_aruco
from .detect import Detection, MarkerTracker, detect_marker1
from .pose import estimate_marker_pose
from .render import Background, check_background, check_blur, projected_ellipse_centres, render_view

__all__ = ["VisionMeasurement"]

Policy = Literal["hold", "predict"]


class VisionMeasurement(FixedSettings):
    """Render + detect Marker1 as the simulation's measurement source.

    Parameters
    ----------
    camera
        The camera intrinsics (for rendering and for the pose estimate); it must have an image size.
    policy
        What a missed detection does: ``"hold"`` or ``"predict"`` (see the module docs).
    max_predicted
        With ``policy="predict"``: the most steps in a row that a prediction stands in for a missed
        detection (a whole number >= 0; 0 predicts nothing). Predicted pixels that would leave the
        image end the prediction sooner. Then the measurement reports no pixels (the servo brakes and
        holds) until the marker is detected again.
    tracking
        Search near the last detection first (`MarkerTracker`); else a full-frame search each step.
    estimate_depth
        Estimate the plate's pose from the four centres (`estimate_marker_pose`) and report the
        circles' depths, for ``depth="true"`` runs; a prediction reports the last estimated depths.
    background, blur_sigma, noise_std
        Passed to `render_view`.
    seed
        Seed of the renderer's noise (a whole number >= 0; runs are reproducible).
    marker
        ``"marker1"`` (the course's colour marker: track `marker1_circle_centres`) or ``"aruco"``
        (a printable 4×4 ArUco marker on the same plate: track `qpservo.vision.aruco.aruco_corners`).
    aruco_id
        The ArUco marker's id (with ``marker="aruco"``).

    Attributes
    ----------
    detection_times
        Detection time of each step so far [s].
    misses
        Steps whose detection failed (predicted or not).
    predictions
        Steps answered with a prediction.

    Raises
    ------
    ShapeError
        If an argument has the wrong type (a camera that is not a `Camera`, a flag that is not a bool,
        a count that is not a whole number).
    RangeError
        If a value is out of range or not one of the choices.
    NonFiniteError
        If ``blur_sigma`` or ``noise_std`` is NaN or inf.

    Notes
    -----
    The settings (the arguments above) are checked and fixed when it is built: assigning one raises
    `AttributeError` (the marker's texture and the tracker are made from them then). Build a new one.
    """

    _settings = (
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
    )

    def __init__(
        self,
        camera: Camera,
        *,
        policy: Policy = "hold",
        max_predicted: int = 5,
        tracking: bool = True,
        estimate_depth: bool = False,
        background: Background = (128, 128, 128),
        blur_sigma: float = 0.0,
        noise_std: float = 0.0,
        seed: int = 0,
        marker: Literal["marker1", "aruco"] = "marker1",
        aruco_id: int = 0,
    ) -> None:
        camera_with_image(camera)
        if policy not in ("hold", "predict"):
            raise RangeError(f'policy: expected "hold" or "predict", got {policy!r}')
        if marker not in ("marker1", "aruco"):
            raise RangeError(f'marker: expected "marker1" or "aruco", got {marker!r}')
        self.max_predicted = whole(max_predicted, "max_predicted", least=0, what="steps")
        self.tracking = flag(tracking, "tracking")
        self.estimate_depth = flag(estimate_depth, "estimate_depth")
        self.blur_sigma = check_blur(blur_sigma)
        self.noise_std = real(noise_std, "noise_std", units="grey levels", least=0.0)
        self.seed = whole(seed, "seed", least=0, what="a seed")
        self.background = check_background(camera, background)
        self.marker = marker
        self.aruco_id = whole(aruco_id, "aruco_id", least=0, what="an ArUco marker id")
        self._texture = aruco_texture(aruco_id) if marker == "aruco" else None
        self.camera = camera
        self.policy: Policy = policy
        self.detection_times: list[float] = []
        self.misses = 0
        self.predictions = 0
        self.reset()

    def reset(self) -> None:
        """Start a new run: fresh tracker, noise generator and history."""
        self._tracker = MarkerTracker() if self.tracking and self.marker == "marker1" else None
        self._rng = np.random.default_rng(self.seed)
        self._frame: np.ndarray | None = None
        self._forget()
        self.detection_times = []
        self.misses = 0
        self.predictions = 0

    def _forget(self) -> None:
        """Drop the history a prediction extrapolates from."""
        self._last: FloatArray | None = None  # the last measured or predicted pixels
        self._measured: FloatArray | None = None  # the last measured pixels
        self._velocity: FloatArray | None = None  # their image velocity [px / step]
        self._depths: FloatArray | None = None  # the last estimated depths
        self._run = 0  # predicted steps since the last measurement

    def _missed(self, exc: MarkerNotFound, elapsed: float) -> Measurement:
        """The measurement of a step whose detection failed: a bounded prediction, or no pixels."""
        self.misses += 1
        if self.policy != "predict" or self._last is None:
            return Measurement(None, None, elapsed=elapsed, reason=str(exc))
        if self._run >= self.max_predicted:
            run = self._run
            self._forget()
            return Measurement(
                None, None, elapsed=elapsed, reason=f"{exc}; prediction stopped after {run} steps (max_predicted)"
            )
        guess = self._last if self._velocity is None else self._last + self._velocity
        if not self.camera.in_image(guess).all():
            self._forget()
            return Measurement(None, None, elapsed=elapsed, reason=f"{exc}; the prediction would leave the image")
        self._run += 1
        self._last = guess
        self.predictions += 1
        depths = None if self._depths is None else self._depths.copy()
        reason = f"predicted ({self._run} of at most {self.max_predicted}): {exc}"
        return Measurement(guess.copy(), depths, elapsed=elapsed, reason=reason, predicted=True)

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        """Render the view and detect the four circle centres.

        Parameters
        ----------
        camera_pose, marker_pose
            ``(4, 4)`` world-from-camera (optical frame) and world-from-Marker.
        points
            ``(4, 3)`` the tracked points in the Marker frame [m]: Marker1's circle centres
            (`marker1_circle_centres`), or the ArUco marker's corners.

        Returns
        -------
        Measurement
            The ``(4, 2)`` centres [px] in the detector's order; after a missed detection a bounded
            prediction (``predicted=True``) or no pixels.
        """
        if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] != 3:
            raise ShapeError(f"points: expected an (N, 3) array [m] in the Marker frame, got {points!r}")
        if points.shape[0] != 4:
            what = (
                "the ArUco marker's 4 corners (aruco_corners())"
                if self.marker == "aruco"
                else ("Marker1's 4 circle centres (marker1_circle_centres())")
            )
            raise ShapeError(f"points: the vision loop measures {what}; got {points.shape[0]} points")
        image = render_view(
            self.camera,
            camera_pose,
            marker_pose,
            background=self.background,
            blur_sigma=self.blur_sigma,
            noise_std=self.noise_std,
            rng=self._rng,
            out=self._frame,
            texture=self._texture,
        )
        self._frame = image
        t0 = time.perf_counter()
        try:
            if self.marker == "aruco":
                det: Detection | ArucoDetection = detect_aruco(image, marker_id=self.aruco_id)
            elif self._tracker is not None:
                det = self._tracker.update(image)
            else:
                det = detect_marker1(image)
        except MarkerNotFound as exc:
            elapsed = time.perf_counter() - t0
            self.detection_times.append(elapsed)
            return self._missed(exc, elapsed)
        centres = np.array(det.centres, dtype=float)
        depths = None
        if self.estimate_depth and self.marker == "marker1":
            depths = np.asarray(estimate_marker_pose(self.camera, centres).depths, dtype=float)
        elapsed = time.perf_counter() - t0
        if self.marker == "aruco":
            # Corners of a square have no perspective bias: the truth is their projection.
            pc = marker_points_in_camera(camera_pose, marker_pose, points)
            truth = self.camera.project(pc)[0] if (pc[:, 2] > 0).all() else None
            if depths is None and self.estimate_depth and truth is not None:
                depths = pc[:, 2].copy()
        else:
            truth = projected_ellipse_centres(self.camera, camera_pose, marker_pose)
        self.detection_times.append(elapsed)
        if self._measured is not None:
            self._velocity = (centres - self._measured) / (self._run + 1)
        self._last, self._measured, self._run = centres, centres, 0
        if depths is not None:
            self._depths = depths
        return Measurement(centres.copy(), depths, elapsed=elapsed, truth=truth)
