"""Vision for qpservo: render the camera's view of Marker1 and detect the marker.

Importing this subpackage imports OpenCV (``cv2``); ``import qpservo`` does not.

Conventions
-----------
* Poses are ``(4, 4)`` float64 world-from-frame homogeneous transforms; the
  camera pose is that of its optical frame (x right, y down, z forward).
* Images are ``(height, width, 3)`` uint8 BGR arrays (OpenCV's order); pixel
  ``(0, 0)`` is the centre of the top-left pixel, u right, v down, the same as
  :class:`qpservo.camera.Camera`.
* The four circles are ordered red first (printed top-left), then printed
  top-right, bottom-right, bottom-left: clockwise in an image of the printed face.
"""

from __future__ import annotations

from .detect import Detection, MarkerTracker, detect_marker1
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
    "Detection",
    "Marker1Geometry",
    "MarkerTracker",
    "camera_from_marker",
    "detect_marker1",
    "marker1_circle_centres",
    "marker1_geometry",
    "marker1_plate_corners",
    "marker1_texture",
    "marker_homography",
    "perspective_bias",
    "projected_circle_centres",
    "projected_ellipse_centres",
    "render_view",
    "texture_to_marker",
]
