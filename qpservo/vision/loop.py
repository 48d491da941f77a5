"""Vision in the servo loop: render the camera's view, detect Marker1, hand the centres to the loop.

:class:`VisionMeasurement` is a measurement source for `qpservo.simulate`: each step it renders the
1024×768 view of the marker (the simulated camera; not timed), runs the detector (timed: with
``tau="measured"`` the detection time is part of the step's compute time τ) and returns the four
circle centres in the detector's order. Track ``points=marker1_circle_centres()`` (or ``4``) so the
loop's targets are these same features.

A missed detection never crashes the run. Two policies:

``"hold"``
    Report no measurement: the robot holds still this step and the trace counts it as lost.
``"predict"``
    Keep the last measurement and extrapolate it at the last measured image velocity; the loop
    acts on the prediction, and the trace still counts the step as lost.

The trace's tracking error is taken from where the circles truly are (their exact image ellipse
centres, `projected_ellipse_centres`), so detection noise is neither hidden nor counted twice.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from .._validation import FloatArray
from ..camera import Camera
from ..errors import MarkerNotFound, RangeError, ShapeError
from ..measurement import Measurement, marker_points_in_camera
from .aruco import ArucoDetection, aruco_texture, detect_aruco
from .detect import Detection, MarkerTracker, detect_marker1
from .pose import estimate_marker_pose
from .render import Background, projected_ellipse_centres, render_view

__all__ = ["VisionMeasurement"]

Policy = Literal["hold", "predict"]


class VisionMeasurement:
    """Render + detect Marker1 as the simulation's measurement source.

    Parameters
    ----------
    camera
        The camera intrinsics (for rendering and for the pose estimate).
    policy
        What a missed detection does: ``"hold"`` or ``"predict"`` (see the module docs).
    tracking
        Search near the last detection first (`MarkerTracker`); else a full-frame search each step.
    estimate_depth
        Estimate the plate's pose from the four centres (`estimate_marker_pose`) and report the
        circles' depths, for ``depth="true"`` runs.
    background, blur_sigma, noise_std
        Passed to `render_view`.
    seed
        Seed of the renderer's noise (runs are reproducible).
    marker
        ``"marker1"`` (the course's colour marker: track `marker1_circle_centres`) or ``"aruco"``
        (a printable 4×4 ArUco marker on the same plate: track `qpservo.vision.aruco.aruco_corners`).
    aruco_id
        The ArUco marker's id (with ``marker="aruco"``).
    """

    def __init__(
        self,
        camera: Camera,
        *,
        policy: Policy = "hold",
        tracking: bool = True,
        estimate_depth: bool = False,
        background: Background = (128, 128, 128),
        blur_sigma: float = 0.0,
        noise_std: float = 0.0,
        seed: int = 0,
        marker: Literal["marker1", "aruco"] = "marker1",
        aruco_id: int = 0,
    ) -> None:
        if policy not in ("hold", "predict"):
            raise RangeError(f'policy: expected "hold" or "predict", got {policy!r}')
        if marker not in ("marker1", "aruco"):
            raise RangeError(f'marker: expected "marker1" or "aruco", got {marker!r}')
        self.marker = marker
        self.aruco_id = aruco_id
        self._texture = aruco_texture(aruco_id) if marker == "aruco" else None
        self.camera = camera
        self.policy: Policy = policy
        self.tracking = tracking
        self.estimate_depth = estimate_depth
        self.background = background
        self.blur_sigma = blur_sigma
        self.noise_std = noise_std
        self.seed = seed
        self.detection_times: list[float] = []
        self.misses = 0
        self.reset()

    def reset(self) -> None:
        """Start a new run: fresh tracker, noise generator and history."""
        self._tracker = MarkerTracker() if self.tracking and self.marker == "marker1" else None
        self._rng = np.random.default_rng(self.seed)
        self._last: FloatArray | None = None
        self._velocity: FloatArray | None = None
        self._frame: np.ndarray | None = None
        self.detection_times = []
        self.misses = 0

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        """Render the view, detect the four circle centres; ``points`` must be the 4 circles."""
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
            self.misses += 1
            if self.policy == "predict" and self._last is not None:
                step = self._velocity if self._velocity is not None else 0.0
                guess = self._last + step
                self._last = guess
                return Measurement(guess, None, elapsed=elapsed, reason=f"predicted: {exc}", predicted=True)
            return Measurement(None, None, elapsed=elapsed, reason=str(exc))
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
        if self._last is not None:
            self._velocity = centres - self._last
        self._last = centres
        return Measurement(centres, depths, elapsed=elapsed, truth=truth)
