"""Vision for qpservo: render the camera's view of Marker1 and detect the marker.

Importing this subpackage imports OpenCV (``cv2``); ``import qpservo`` does not.

* `render_view`: the camera's 1024×768 view of the plate (a few ms).
* `detect_marker1`: the four circle centres with sub-pixel accuracy, or
  `qpservo.errors.MarkerNotFound` saying why (about 1.1 ms a frame: ``python -m benchmarks.vision``);
  `MarkerTracker` and `refit_marker1` look near the last detection first.
* `perspective_bias`, `projected_ellipse_centres`, `projected_circle_centres`:
  where the detector should find the circles, and how far that is from the
  projections of their 3-D centres; `estimate_marker_pose` removes the
  difference from a detection and gives the plate's pose and depths.
* `marker1_circle_centres`, `marker1_geometry`, `marker1_texture`: the
  marker's geometry, measured from the shipped texture.
* `aruco_texture`, `aruco_corners`, `detect_aruco`: a printable 4×4 ArUco
  marker on the same plate, its four corners the points (no perspective bias).
* `qpservo.vision.loop.VisionMeasurement`: render + detect as the servo
  loop's measurement source (``marker="marker1"`` or ``"aruco"``).

Conventions
-----------
* Poses are ``(4, 4)`` float64 world-from-frame homogeneous transforms; the
  camera pose is that of its optical frame (x right, y down, z forward).
* Images are ``(height, width, 3)`` uint8 BGR arrays (OpenCV's order); pixel
  ``(0, 0)`` is the centre of the top-left pixel, u right, v down, the same as
  `qpservo.camera.Camera`.
* The four circles are ordered red first (printed top-left), then printed
  top-right, bottom-right, bottom-left: clockwise in an image of the printed face.
"""

from __future__ import annotations

from .aruco import ArucoDetection, aruco_corners, aruco_texture, detect_aruco
from .detect import Detection, MarkerTracker, detect_marker1, refit_marker1
from .marker import (
    MARKER1_PIXEL_SIZE,
    MARKER1_PLATE_SIZE,
    MARKER1_TEXTURE_OFFSET,
    Marker1Geometry,
    marker1_circle_centres,
    marker1_geometry,
    marker1_plate_corners,
    marker1_texture,
    texture_to_marker,
)
from .pose import MarkerPoseEstimate, estimate_marker_pose
from .render import (
    camera_from_marker,
    marker_homography,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
    render_view,
)

__all__ = [
    "MARKER1_PIXEL_SIZE",
    "MARKER1_PLATE_SIZE",
    "MARKER1_TEXTURE_OFFSET",
    "ArucoDetection",
    "Detection",
    "Marker1Geometry",
    "MarkerPoseEstimate",
    "MarkerTracker",
    "aruco_corners",
    "aruco_texture",
    "camera_from_marker",
    "detect_aruco",
    "detect_marker1",
    "estimate_marker_pose",
    "marker1_circle_centres",
    "marker1_geometry",
    "marker1_plate_corners",
    "marker1_texture",
    "marker_homography",
    "perspective_bias",
    "projected_circle_centres",
    "projected_ellipse_centres",
    "refit_marker1",
    "render_view",
    "texture_to_marker",
]
