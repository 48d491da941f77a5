"""Partly covered circles: the detector and its refit path are right or say MarkerNotFound, never silently wrong.

Issue 13, defect 5: a white (glare) or plate-coloured patch over 6-15 % of one circle passed the old
ellipse checks and moved that centre by up to 4.2 px. Here patches of four colours and four shapes
cover 2-30 % of one circle of rendered frames; a detection more than 1.5 px from the exact ellipse
centres (`projected_ellipse_centres`) anywhere is a silent error.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from qpservo.camera import Camera
from qpservo.errors import MarkerNotFound
from qpservo.vision import (
    MarkerTracker,
    detect_marker1,
    marker1_geometry,
    marker_homography,
    projected_ellipse_centres,
    refit_marker1,
    render_view,
)

CAM = Camera.from_fov(50.0, 1024, 768)
EYE = np.eye(4)
FACING = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
COLOURS = {"grey": (128, 128, 128), "white": (255, 255, 255), "plate": (0, 255, 0), "black": (0, 0, 0)}
SHAPES = ("bar", "disc", "crescent", "corner", "inner")
COVERAGES = (0.02, 0.04, 0.06, 0.08, 0.10, 0.15, 0.20, 0.30)
TOLERANCE = 1.5  # [px]


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def pose(distance: float, tilt_deg: float, tilt_dir: float, spin: float, du: float, dv: float) -> np.ndarray:
    """Camera-from-Marker (the camera is the world frame)."""
    T = np.eye(4)
    tilt_axis = np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0])
    T[:3, :3] = axis_angle(tilt_axis, np.radians(tilt_deg)) @ axis_angle(np.array([0.0, 0.0, 1.0]), spin) @ FACING
    T[:3, 3] = (du * distance, dv * distance, distance)
    return T


#: (pose, covered circle, direction of the patch from the circle's centre [rad])
CASES = [
    (pose(0.35, 20.0, 0.4, 0.3, 0.0, 0.0), 1, 0.3),
    (pose(0.5, 0.0, 0.0, 0.0, 0.05, 0.02), 2, 2.2),
    (pose(0.55, 35.0, 1.9, -0.8, -0.1, 0.05), 0, 4.0),
    (pose(0.75, 15.0, 3.0, 1.2, 0.15, -0.1), 3, 5.1),
    (pose(1.0, 40.0, 5.0, 2.5, -0.2, 0.1), 1, 1.1),
    (pose(1.4, 25.0, 2.5, -2.0, 0.1, 0.15), 2, 3.3),
]


def circle_conic(T: np.ndarray, k: int) -> np.ndarray:
    """The image conic ``C`` of circle ``k``: ``(u, v, 1) C (u, v, 1)ᵀ < 0`` inside it."""
    geo = marker1_geometry()
    c0, r0 = geo.texture_centres[k]
    rho = geo.texture_radii[k]
    Q = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [-c0, -r0, c0 * c0 + r0 * r0 - rho * rho]])
    Hi = np.linalg.inv(marker_homography(CAM, EYE, T))
    C = Hi.T @ Q @ Hi
    centre = projected_ellipse_centres(CAM, EYE, T)[k]
    return C if np.array([*centre, 1.0]) @ C @ np.array([*centre, 1.0]) < 0 else -C


def draw_patch(mask: np.ndarray, shape: str, centre: np.ndarray, r: float, phi: float, t: float) -> None:
    """Draw patch ``shape`` (grown by ``t`` in 0..1) into the uint8 ``mask`` in place; ``centre`` in mask pixels."""
    d = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-d[1], d[0]])
    if shape == "bar":  # a straight edge cutting a chord, extending out over the plate
        a, b = centre + d * r * (1.0 - 2.0 * t), centre + d * 1.6 * r
        poly = np.array([a + 1.3 * r * n, b + 1.3 * r * n, b - 1.3 * r * n, a - 1.3 * r * n])
    elif shape == "corner":  # the corner of a square poking in
        tip = centre + d * r * (1.2 - 2.2 * t)
        poly = np.array([tip, tip + 3 * r * (d + n), tip + 4 * r * d, tip + 3 * r * (d - n)])
    else:  # a disc coming in from outside, small (a finger tip) or large (a crescent); or a spot inside
        rad = {"disc": 0.6, "crescent": 3.0, "inner": 0.6}[shape] * r
        p = centre + d * 0.3 * r if shape == "inner" else centre + d * (r + rad - 2.0 * t * rad)
        rad *= t if shape == "inner" else 1.0
        cv2.circle(mask, (round(p[0] * 16), round(p[1] * 16)), round(rad * 16), 1, -1, cv2.LINE_8, 4)
        return
    cv2.fillConvexPoly(mask, np.round(poly * 16).astype(np.int32), 1, cv2.LINE_8, 4)


def occluded(
    clean: np.ndarray, T: np.ndarray, k: int, shape: str, phi: float, coverage: float, colour: str
) -> tuple[np.ndarray, float]:
    """``clean`` with a patch of ``colour`` over ``coverage`` of circle ``k``'s area; returns it and the coverage."""
    C = circle_conic(T, k)
    centre = projected_ellipse_centres(CAM, EYE, T)[k]
    level = -(C[2, 2] + C[:2, 2] @ centre)
    axes = 1.0 / np.sqrt(np.linalg.eigvalsh(C[:2, :2] / level))
    r = float(np.sqrt(axes[0] * axes[1]))
    half = math.ceil(2.0 * axes.max()) + 2
    x0, y0 = max(round(centre[0]) - half, 0), max(round(centre[1]) - half, 0)
    x1, y1 = min(round(centre[0]) + half, clean.shape[1]), min(round(centre[1]) + half, clean.shape[0])
    v, u = np.mgrid[y0:y1, x0:x1].astype(float)
    value = C[0, 0] * u * u + 2 * C[0, 1] * u * v + C[1, 1] * v * v + 2 * C[0, 2] * u + 2 * C[1, 2] * v + C[2, 2]
    inside8 = (value < 0).astype(np.uint8)
    area = int(inside8.sum())
    local = centre - (x0, y0)
    # patches stay on the plate (its edge is 1.97 radii from a circle's centre): one that cuts the plate's
    # green ring is refused by the coarse search before any ellipse check
    reach = np.zeros_like(inside8)
    cv2.circle(reach, (round(local[0] * 16), round(local[1] * 16)), round(1.7 * r * 16), 1, -1, cv2.LINE_8, 4)

    def patch(t: float) -> np.ndarray:
        mask = np.zeros_like(inside8)
        draw_patch(mask, shape, local, r, phi, t)
        return mask & reach

    lo, hi = 0.0, 1.0
    for _ in range(16):  # bisect the patch's growth for the wanted coverage
        if cv2.countNonZero(patch(0.5 * (lo + hi)) & inside8) < coverage * area:
            lo = 0.5 * (lo + hi)
        else:
            hi = 0.5 * (lo + hi)
    mask = patch(hi)
    out = clean.copy()
    out[y0:y1, x0:x1][mask.astype(bool)] = COLOURS[colour]
    return out, cv2.countNonZero(mask & inside8) / area


def test_patch_generator_hits_the_coverage() -> None:
    T, k, phi = CASES[1]
    clean = render_view(CAM, EYE, T)
    for shape in SHAPES:
        for coverage in (0.02, 0.15, 0.30):
            img, got = occluded(clean, T, k, shape, phi, coverage, "white")
            assert abs(got - coverage) < 0.01
            assert (img != clean).any()


def test_partly_covered_circles_are_never_silently_wrong() -> None:
    """Every frame is found within 1.5 px, or refused, by the full search and by the refit near the last centres."""
    outcomes = {"found": 0, "refused": 0, "wrong": []}
    for case, (T, k, phi) in enumerate(CASES):
        clean = render_view(CAM, EYE, T)
        truth = projected_ellipse_centres(CAM, EYE, T)
        last = detect_marker1(clean)  # what a tracker saw the frame before
        for shape in SHAPES:
            for colour in COLOURS:
                for coverage in COVERAGES:
                    img, _ = occluded(clean, T, k, shape, phi, coverage, colour)
                    if (case + len(colour)) % 2:  # soften half the patches' edges (defocus, glare)
                        img = cv2.GaussianBlur(img, (0, 0), 0.8)
                    for path in ("detect", "refit"):
                        try:
                            det = (
                                detect_marker1(img) if path == "detect" else refit_marker1(img, last.centres, last.axes)
                            )
                        except MarkerNotFound:
                            outcomes["refused"] += 1
                            continue
                        err = float(np.hypot(*(det.centres - truth).T).max())
                        if err > TOLERANCE:
                            outcomes["wrong"].append((case, shape, colour, coverage, path, round(err, 2)))
                        else:
                            outcomes["found"] += 1
    assert outcomes["wrong"] == [], outcomes["wrong"]
    assert outcomes["found"] > 0  # not everything is refused: a spot inside a circle leaves its edge intact


@pytest.mark.parametrize("colour", ["white", "plate"])
def test_the_reported_case_is_refused(colour: str) -> None:
    """The issue's case: glare or plate colour over a few per cent of one circle, a straight edge across it."""
    T, k, phi = CASES[1]
    clean = render_view(CAM, EYE, T)
    truth = projected_ellipse_centres(CAM, EYE, T)
    for coverage in (0.02, 0.03, 0.04, 0.06, 0.10, 0.15):
        img, _ = occluded(clean, T, k, "bar", phi, coverage, colour)
        try:
            det = detect_marker1(img)
        except MarkerNotFound as exc:
            assert "not an ellipse" in str(exc)
        else:
            assert np.hypot(*(det.centres - truth).T).max() <= TOLERANCE


def test_tracker_refuses_a_covered_circle_after_clean_frames() -> None:
    T, k, phi = CASES[0]
    clean = render_view(CAM, EYE, T)
    truth = projected_ellipse_centres(CAM, EYE, T)
    for colour in COLOURS:
        for coverage in (0.02, 0.04, 0.06, 0.10, 0.30):
            tracker = MarkerTracker()
            tracker.update(clean)
            tracker.update(clean)
            img, _ = occluded(clean, T, k, "crescent", phi, coverage, colour)
            try:
                det = tracker.update(img)
            except MarkerNotFound:
                continue
            assert np.hypot(*(det.centres - truth).T).max() <= TOLERANCE


def test_a_foreign_disc_over_a_circle_breaks_the_plane() -> None:
    """A blue disc (a sticker) 1.45 times the size of a circle, over it but off its centre: the other three
    circles fix the plane, and this ellipse does not fit it."""
    T = pose(0.6, 20.0, 0.8, 0.3, 0.0, 0.0)
    img = render_view(CAM, EYE, T)
    truth = projected_ellipse_centres(CAM, EYE, T)
    r = float(detect_marker1(img).radii[2])
    u, v = truth[2] + (0.4 * r, 0.1 * r)
    cv2.circle(img, (round(u * 16), round(v * 16)), round(1.47 * r * 16), (255, 0, 0), -1, cv2.LINE_AA, 4)
    with pytest.raises(MarkerNotFound, match="not one view of the marker"):
        detect_marker1(img)
