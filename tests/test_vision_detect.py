"""The Marker1 detector: accuracy on rendered frames and real photos, refusals, tracking."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from qpservo.camera import Camera
from qpservo.errors import MarkerNotFound, ShapeError
from qpservo.vision import (
    Detection,
    MarkerTracker,
    detect_marker1,
    estimate_marker_pose,
    marker1_plate_corners,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
    refit_marker1,
    render_view,
)

PHOTOS = Path(__file__).parent / "data" / "photos"
LABELS = json.loads((PHOTOS / "labels.json").read_text())["images"]
CAM = Camera.from_fov(50.0, 1024, 768)
EYE = np.eye(4)
FACING = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def marker_pose(
    distance: float, tilt: float, tilt_dir: float, spin: float, du: float = 0.0, dv: float = 0.0
) -> np.ndarray:
    """Camera-from-Marker: ``distance`` ahead, tilted by ``tilt`` about an in-plane axis, spun about the view axis."""
    T = np.eye(4)
    tilt_axis = np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0])
    T[:3, :3] = axis_angle(tilt_axis, tilt) @ axis_angle(np.array([0.0, 0.0, 1.0]), spin) @ FACING
    T[:3, 3] = (du * distance, dv * distance, distance)
    return T


def plate_in_view(T: np.ndarray, margin: float = 4.0) -> bool:
    corners = marker1_plate_corners() @ T[:3, :3].T + T[:3, 3]
    return bool((corners[:, 2] > 0.05).all() and CAM.in_image(CAM.project(corners)[0], margin=margin).all())


FRONT = marker_pose(0.55, np.radians(25), 0.7, 0.4)


@pytest.fixture(scope="module")
def front_image() -> np.ndarray:
    return render_view(CAM, EYE, FRONT)


# --------------------------------------------------------------------------- rendered frames


def placed_pose(distance: float, tilt: float, tilt_dir: float, spin: float, fu: float, fv: float) -> np.ndarray | None:
    """A pose with the whole plate in view, shifted by fractions ``fu``, ``fv`` of the room left around it."""
    T = marker_pose(distance, tilt, tilt_dir, spin)
    if not plate_in_view(T):
        return None
    uv = CAM.project(marker1_plate_corners() @ T[:3, :3].T + T[:3, 3])[0]
    room_u = (uv[:, 0].min() - 5.0, CAM.width - 6.0 - uv[:, 0].max())
    room_v = (uv[:, 1].min() - 5.0, CAM.height - 6.0 - uv[:, 1].max())
    shift_u = fu * (room_u[1] if fu > 0 else room_u[0])
    shift_v = fv * (room_v[1] if fv > 0 else room_v[0])
    for scale in (0.9, 0.5, 0.0):
        S = T.copy()
        S[0, 3] += scale * shift_u * T[2, 3] / CAM.fx
        S[1, 3] += scale * shift_v * T[2, 3] / CAM.fy
        if plate_in_view(S):
            return S
    return None


@settings(max_examples=40, deadline=None)
@given(
    distance=st.floats(0.3, 1.0),
    tilt=st.floats(0.0, np.radians(40)),
    tilt_dir=st.floats(0.0, 2 * np.pi),
    spin=st.floats(-np.pi, np.pi),
    fu=st.floats(-1.0, 1.0),
    fv=st.floats(-1.0, 1.0),
    blur=st.sampled_from([0.0, 0.0, 0.7, 1.5]),
    noise=st.sampled_from([0.0, 0.0, 3.0, 8.0]),
)
def test_rendered_frames_within_half_a_pixel(
    distance: float, tilt: float, tilt_dir: float, spin: float, fu: float, fv: float, blur: float, noise: float
) -> None:
    T = placed_pose(distance, tilt, tilt_dir, spin, fu, fv)
    assume(T is not None)
    assert T is not None
    img = render_view(CAM, EYE, T, blur_sigma=blur, noise_std=noise, rng=1)
    det = detect_marker1(img)
    ellipse = projected_ellipse_centres(CAM, EYE, T)
    assert np.hypot(*(det.centres - ellipse).T).max() <= 0.5
    # the same statement about the true projections, once the perspective bias is removed
    truth = projected_circle_centres(CAM, EYE, T)
    assert np.hypot(*(det.centres - perspective_bias(CAM, EYE, T) - truth).T).max() <= 0.5
    # and the bias can be removed from the detection alone
    est = estimate_marker_pose(CAM, det.centres)
    assert np.hypot(*(est.centres - truth).T).max() <= 0.5
    assert np.linalg.norm(est.pose[:3, 3] - T[:3, 3]) < 0.01


def test_home_like_view_is_exact_and_in_order(front_image: np.ndarray) -> None:
    det = detect_marker1(front_image)
    ellipse = projected_ellipse_centres(CAM, EYE, FRONT)
    assert np.hypot(*(det.centres - ellipse).T).max() < 0.15
    assert det.fit_rms.max() < 0.5 and (det.fill_ratio > 0.99).all()


def test_detector_reports_the_order_not_the_pose() -> None:
    """Spinning the marker by 90° moves the red circle, and the order follows it."""
    for spin in (0.0, np.pi / 2, np.pi, -np.pi / 2):
        T = marker_pose(0.6, 0.0, 0.0, spin)
        det = detect_marker1(render_view(CAM, EYE, T))
        assert np.hypot(*(det.centres - projected_ellipse_centres(CAM, EYE, T)).T).max() < 0.3
        assert np.allclose(det.radii, CAM.fx * 0.03556 / (0.6 - 0.0051), atol=0.2)  # face-on: circles of 35.56 mm


def test_red_things_off_the_plate_are_ignored(front_image: np.ndarray) -> None:
    img = front_image.copy()
    cv2.circle(img, (80, 80), 50, (0, 60, 250), -1)  # an orange-red disc on the background (a spoon)
    cv2.circle(img, (950, 700), 40, (200, 30, 20), -1)  # a blue one
    det = detect_marker1(img)
    assert np.hypot(*(det.centres - projected_ellipse_centres(CAM, EYE, FRONT)).T).max() < 0.3


# --------------------------------------------------------------------------- real photos


@pytest.mark.parametrize("label", LABELS, ids=[e["file"].split("/")[-1] for e in LABELS])
def test_photos_within_labels(label: dict) -> None:
    img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
    assert img is not None
    det = detect_marker1(img)
    err = np.hypot(*(det.centres - np.array(label["centres"])).T)
    assert err.max() <= 1.5, err  # within the hand-labelling tolerance, in the labels' order
    assert np.allclose(det.radii, label["radii"], atol=1.5)


@pytest.mark.parametrize(
    ("cast", "gains"),
    [("cool", (1.3, 1.0, 0.75)), ("green tint", (1.0, 1.25, 1.0)), ("magenta tint", (1.0, 0.85, 1.0))],
)
def test_photos_under_a_colour_cast_are_found_where_they_are(cast: str, gains: tuple[float, float, float]) -> None:
    """A camera's fixed white balance (BGR gains): the coarse colour classes are found again on a
    grey-world balanced copy; the centres come from the image as it is, within the labels' tolerance."""
    for label in LABELS:
        img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
        assert img is not None
        tinted = np.clip(img * np.array(gains), 0, 255).astype(np.uint8)
        det = detect_marker1(tinted)
        err = np.hypot(*(det.centres - np.array(label["centres"])).T)
        assert err.max() <= 1.5, (cast, label["file"], err)


def test_a_small_or_tilted_plate_beside_a_bright_background_is_found_where_it_is() -> None:
    """The fitting window of a small (or foreshortened) circle reaches past the plate onto the bright
    table: the edge is traced again at the Otsu level of the window's inscribed ellipse."""
    by_name = {label["file"].split("/")[-1]: label for label in LABELS}
    hard = by_name["marker_color_hard_39.png"]
    img = cv2.imread(str(PHOTOS / hard["file"]), cv2.IMREAD_COLOR)
    assert img is not None
    small = cv2.resize(img, None, fx=0.33, fy=0.33, interpolation=cv2.INTER_AREA)  # radii about 16 px
    det = detect_marker1(small)
    expected = (np.array(hard["centres"]) + 0.5) * 0.33 - 0.5  # pixel centres scale about the corner
    assert np.hypot(*(det.centres - expected).T).max() <= 1.0
    # A 60° foreshortening along 45°, at half size, on a grey border.
    easy = by_name["marker_color_16.png"]
    img16 = cv2.imread(str(PHOTOS / easy["file"]), cv2.IMREAD_COLOR)
    assert img16 is not None
    a = np.radians(45.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    L = 0.5 * R @ np.diag([0.5, 1.0]) @ R.T
    t = np.array([255.5, 191.5]) - L @ np.array([511.5, 383.5])
    tilted = cv2.warpAffine(img16, np.c_[L, t], (512, 384), flags=cv2.INTER_AREA, borderValue=(110, 110, 110))
    det = detect_marker1(tilted)
    expected = np.array(easy["centres"]) @ L.T + t
    assert np.hypot(*(det.centres - expected).T).max() <= 1.5


@pytest.mark.parametrize("darkening", [0.35, 0.5, 0.65])
def test_a_cast_shadow_across_the_circles_is_found_where_they_are(darkening: float) -> None:
    """A straight shadow edge (3 px penumbra) through the red and the next circle: no single grey level
    traces their edges, chromaticity does."""
    for label in LABELS:
        img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
        assert img is not None
        c = np.array(label["centres"])
        along = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
        normal = np.array([-along[1], along[0]])
        yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
        side = (((xx - c[0, 0]) * normal[0] + (yy - c[0, 1]) * normal[1]) > 0).astype(np.float32)
        shade = cv2.GaussianBlur(side, (0, 0), 3)[..., None]
        shadowed = np.clip(img * (1.0 - darkening * shade), 0, 255).astype(np.uint8)
        det = detect_marker1(shadowed)
        assert np.hypot(*(det.centres - c).T).max() <= 1.5, (label["file"], darkening)


def test_refusals_say_what_to_check() -> None:
    label = LABELS[0]
    img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
    assert img is not None
    with pytest.raises(MarkerNotFound, match="RGB image"):
        detect_marker1(np.ascontiguousarray(img[:, :, ::-1]))  # RGB given where BGR is expected
    with pytest.raises(MarkerNotFound, match="min_radius"):
        detect_marker1(img, min_radius=1e4)


def test_washed_out_photos_are_found_where_they_are() -> None:
    """Saturation halved (a pale print, haze): the colour classes are found again with the saturation
    doubled; the centres come from the image as it is."""
    for label in LABELS:
        img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
        assert img is not None
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.float32)
        hsv[..., 1] *= 0.5
        pale = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
        det = detect_marker1(pale)
        assert np.hypot(*(det.centres - np.array(label["centres"])).T).max() <= 1.5, label["file"]


def test_a_frame_without_a_marker_stays_refused_after_white_balance() -> None:
    """The balanced retry classifies a colour cast's plate; it does not make one where there is none."""
    rng = np.random.default_rng(0)
    clutter = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    tinted = np.clip(clutter * np.array([1.4, 0.8, 0.7]), 0, 255).astype(np.uint8)
    for frame in (clutter, tinted, np.full((480, 640, 3), (40, 200, 40), np.uint8)):
        with pytest.raises(MarkerNotFound):
            detect_marker1(frame)


@pytest.mark.parametrize(
    "change",
    ["rotate90", "rotate180", "darker", "noisier", "jpeg", "smaller"],
)
def test_photo_variations(change: str) -> None:
    """Changes a new photo may bring: the order follows a rotation, and the centres stay put."""
    label = next(e for e in LABELS if e["file"].endswith("hard_13.png"))
    img = cv2.imread(str(PHOTOS / label["file"]), cv2.IMREAD_COLOR)
    lab = np.array(label["centres"])
    h, w = img.shape[:2]
    kwargs: dict = {}
    if change == "rotate90":
        img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
        lab = np.column_stack((h - 1 - lab[:, 1], lab[:, 0]))
    elif change == "rotate180":
        img = cv2.rotate(img, cv2.ROTATE_180)
        lab = np.column_stack((w - 1 - lab[:, 0], h - 1 - lab[:, 1]))
    elif change == "darker":
        img = (img * 0.4).astype(np.uint8)
    elif change == "noisier":
        img = np.clip(img + np.random.default_rng(0).normal(0.0, 8.0, img.shape), 0, 255).astype(np.uint8)
    elif change == "jpeg":
        img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 40])[1], cv2.IMREAD_COLOR)
    elif change == "smaller":
        small = cv2.resize(img, None, fx=0.4, fy=0.4, interpolation=cv2.INTER_AREA)
        img = np.full_like(img, 120)
        img[: small.shape[0], : small.shape[1]] = small
        lab = (lab + 0.5) * 0.4 - 0.5
        kwargs["downsample"] = 2
    det = detect_marker1(img, **kwargs)
    assert np.hypot(*(det.centres - lab).T).max() <= 1.0


# --------------------------------------------------------------------------- refusals


def test_black_image_has_no_green_plate() -> None:
    with pytest.raises(MarkerNotFound, match="no green plate"):
        detect_marker1(np.zeros((768, 1024, 3), np.uint8))


@pytest.mark.parametrize("colour", [(0, 160, 0), (90, 130, 80)])
def test_green_image_without_circles(colour: tuple[int, int, int]) -> None:
    with pytest.raises(MarkerNotFound, match="no red or blue circle"):
        detect_marker1(np.full((768, 1024, 3), colour, np.uint8))


@pytest.mark.parametrize("k", range(4))
@pytest.mark.parametrize(("paint", "why"), [((0, 255, 0), "not enough"), ((30, 30, 30), "another colour")])
def test_one_circle_covered(front_image: np.ndarray, k: int, paint: tuple[int, int, int], why: str) -> None:
    img = front_image.copy()
    u, v = np.rint(projected_ellipse_centres(CAM, EYE, FRONT)[k]).astype(int)
    cv2.circle(img, (int(u), int(v)), 70, paint, -1)
    with pytest.raises(MarkerNotFound, match=why):
        detect_marker1(img)


@pytest.mark.parametrize("paint", [(0, 255, 0), (0, 0, 0)])
def test_partly_covered_circle_is_refused(front_image: np.ndarray, paint: tuple[int, int, int]) -> None:
    img = front_image.copy()
    u, v = projected_ellipse_centres(CAM, EYE, FRONT)[2]
    cv2.rectangle(img, (int(u) + 25, int(v) - 40), (int(u) + 70, int(v) + 40), paint, -1)
    with pytest.raises(MarkerNotFound, match="not an ellipse"):
        detect_marker1(img)


def test_extra_blue_circle_is_too_many(front_image: np.ndarray) -> None:
    img = front_image.copy()
    u, v = projected_ellipse_centres(CAM, EYE, FRONT).mean(axis=0)
    cv2.circle(img, (int(u), int(v)), 25, (255, 0, 0), -1)
    with pytest.raises(MarkerNotFound, match="too many"):
        detect_marker1(img)


def test_two_markers_are_refused() -> None:
    left = marker_pose(0.9, 0.0, 0.0, 0.0, -0.2, 0.0)
    right = marker_pose(0.9, 0.0, 0.0, 0.0, 0.2, 0.0)
    img = render_view(CAM, EYE, right, background=render_view(CAM, EYE, left))
    with pytest.raises(MarkerNotFound, match="ambiguous"):
        detect_marker1(img)


def test_plate_seen_from_behind_and_circles_cut_by_the_border() -> None:
    back = marker_pose(0.5, np.pi, 0.0, 0.0)
    with pytest.raises(MarkerNotFound, match="no green plate"):
        detect_marker1(render_view(CAM, EYE, back))
    cut = marker_pose(0.5, 0.0, 0.0, 0.0, 0.55, 0.0)
    with pytest.raises(MarkerNotFound, match="runs off"):
        detect_marker1(render_view(CAM, EYE, cut))


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((768, 1024, 3), np.float32),
        np.zeros((768, 1024), np.uint8),
        np.zeros((768, 1024, 4), np.uint8),
        np.zeros((8, 8, 3), np.uint8),
        [[0, 0, 0]],
    ],
    ids=["float", "grey", "bgra", "tiny", "list"],
)
def test_bad_images_raise_shape_error(image: object) -> None:
    with pytest.raises(ShapeError, match="image"):
        detect_marker1(image)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- result, ROI and tracking


def test_detection_is_frozen(front_image: np.ndarray) -> None:
    det = detect_marker1(front_image)
    assert isinstance(det, Detection)
    with pytest.raises(dataclasses.FrozenInstanceError):
        det.centres = np.zeros((4, 2))  # type: ignore[misc]
    with pytest.raises(ValueError):
        det.centres[0, 0] = 0.0
    assert det.centres.shape == (4, 2) and det.axes.shape == (4, 2) and det.fit_rms.shape == (4,)
    assert 0.0 < det.elapsed < 1.0
    assert det.roi == (0, 0, 1024, 768)


def test_roi_finds_the_same_centres(front_image: np.ndarray) -> None:
    full = detect_marker1(front_image)
    u0, v0, u1, v1 = full.bounding_box()
    roi = (u0 - 60, v0 - 60, u1 - u0 + 120, v1 - v0 + 120)
    part = detect_marker1(front_image, roi=roi)
    assert np.abs(part.centres - full.centres).max() < 0.05
    assert part.roi[0] == int(np.floor(u0 - 60))
    with pytest.raises(MarkerNotFound):
        detect_marker1(front_image, roi=(0, 0, 100, 100))


@pytest.mark.parametrize("refit", [True, False])
def test_tracker_looks_near_the_last_detection_and_falls_back(refit: bool) -> None:
    tracker = MarkerTracker(refit=refit)
    assert tracker.search_region() is None and tracker.predicted_centres() is None
    for k in range(6):  # the marker drifts right by 1 cm a frame
        T = marker_pose(0.6, np.radians(15), 0.3, 0.2, -0.1 + 0.017 * k, 0.05)
        det = tracker.update(render_view(CAM, EYE, T))
        assert np.hypot(*(det.centres - projected_ellipse_centres(CAM, EYE, T)).T).max() < 0.3
    assert tracker.full_searches == 1
    assert (tracker.refits, tracker.roi_hits) == ((5, 0) if refit else (0, 5))
    _, _, w, h = tracker.search_region() or (0, 0, 0, 0)
    assert w < 700 and h < 600
    jump = marker_pose(0.6, 0.0, 0.0, 0.0, 0.35, -0.2)  # far from the last region
    det = tracker.update(render_view(CAM, EYE, jump))
    assert tracker.full_searches == 2
    assert np.hypot(*(det.centres - projected_ellipse_centres(CAM, EYE, jump)).T).max() < 0.3
    with pytest.raises(MarkerNotFound):
        tracker.update(np.zeros((768, 1024, 3), np.uint8))
    assert tracker.last is None


def test_refit_checks_what_it_finds(front_image: np.ndarray) -> None:
    full = detect_marker1(front_image)
    near = refit_marker1(front_image, full.centres + np.array([12.0, -9.0]), full.axes)
    assert np.abs(near.centres - full.centres).max() < 0.05
    assert near.roi[2] < 700
    with pytest.raises(MarkerNotFound, match="not red on green"):
        refit_marker1(front_image, full.centres[[1, 2, 3, 0]], full.axes)  # expects red where a blue circle is
    with pytest.raises(MarkerNotFound, match="order"):
        refit_marker1(front_image, full.centres[[0, 3, 2, 1]], full.axes)  # anticlockwise
    with pytest.raises(MarkerNotFound):
        refit_marker1(front_image, full.centres + 150.0, full.axes)  # nowhere near
    with pytest.raises(ShapeError):
        refit_marker1(front_image, full.centres[:3], full.axes)


@pytest.mark.parametrize("name", ["margin", "refit", "downsample", "min_radius", "min_contrast"])
def test_a_trackers_options_are_fixed_once_built(name: str) -> None:
    """Review defect: they were plain attributes, so ``margin = -1.0`` or ``downsample = 0`` reached
    the next frame's search unchecked; they are checked when the tracker is built."""
    tracker = MarkerTracker()
    with pytest.raises(AttributeError, match=f"{name}: fixed when the MarkerTracker is built"):
        setattr(tracker, name, getattr(tracker, name))
