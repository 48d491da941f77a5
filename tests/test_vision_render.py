"""The renderer of the camera's view of Marker1: geometry, pixel conventions, edge cases."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo.camera import Camera
from qpservo.errors import DepthError, ShapeError
from qpservo.vision import (
    marker1_circle_centres,
    marker1_geometry,
    marker1_plate_corners,
    marker1_texture,
    marker_homography,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
    render_view,
    texture_to_marker,
)

CAM = Camera.from_fov(50.0, 1024, 768)
EYE = np.eye(4)
#: Marker facing the camera as at Home: Marker x → camera −x, y → y, z → −z (towards the camera).
FACING = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
#: The Home poses the lead derived (world-from-optical-frame, world-from-Marker).
HOME_CAMERA = np.array(
    [[-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.31905], [0.0, -1.0, 0.0, 1.69359], [0.0, 0.0, 0.0, 1.0]]
)
HOME_MARKER = np.array(
    [[1.0, 0.0, 0.0, -0.0315], [0.0, 0.0, 1.0, -0.819], [0.0, -1.0, 0.0, 1.649], [0.0, 0.0, 0.0, 1.0]]
)


def rotation(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def marker_in_camera(t: tuple[float, float, float], R: np.ndarray | None = None) -> np.ndarray:
    """Camera-from-Marker pose (the camera sits at the world origin)."""
    T = np.eye(4)
    T[:3, :3] = FACING if R is None else R @ FACING
    T[:3, 3] = t
    return T


TILTED = marker_in_camera((0.03, -0.02, 0.55), rotation("y", 0.5) @ rotation("x", -0.35) @ rotation("z", 0.4))


# --------------------------------------------------------------------------- texture geometry


def test_texture_is_the_shipped_marker() -> None:
    tex = marker1_texture()
    assert tex.shape == (250, 250, 3) and tex.dtype == np.uint8
    assert not tex.flags.writeable
    assert tuple(tex[0, 0]) == (0, 255, 0)  # BGR green plate


def test_circle_centres_are_measured_from_the_file() -> None:
    """Independent check: centroids of the pure-colour pixels (no anti-aliasing weights) and the README values."""
    tex = marker1_texture()
    geo = marker1_geometry()
    red = np.all(tex == (0, 0, 255), axis=2)
    blue = np.all(tex == (255, 0, 0), axis=2)
    rows, cols = np.mgrid[0:250, 0:250]
    assert np.hypot(cols[red].mean() - geo.texture_centres[0, 0], rows[red].mean() - geo.texture_centres[0, 1]) < 0.2
    for k, (c, r) in enumerate(geo.texture_centres[1:], start=1):
        near = blue & (np.hypot(cols - c, rows - r) < 40)
        assert np.hypot(cols[near].mean() - c, rows[near].mean() - r) < 0.2, k
    readme = np.array([[70.0, 71.6], [175.7, 71.6], [175.7, 177.2], [70.0, 177.3]])
    assert np.abs(geo.texture_centres - readme).max() < 0.1
    assert np.allclose(geo.texture_radii, 35.56, atol=0.05)
    assert geo.radius == pytest.approx(0.03556, abs=5e-5)


def test_texture_to_marker_convention() -> None:
    pts = texture_to_marker([[124.5, 124.5], [134.5, 124.5], [124.5, 134.5]])
    assert np.allclose(pts, [[0.0, 0.0, 0.0051], [-0.01, 0.0, 0.0051], [0.0, 0.01, 0.0051]])
    centres = marker1_circle_centres()
    assert centres.shape == (4, 3)
    # red printed top-left: +x_m, -y_m (Rz(180°) between the texture and the Marker frame)
    assert centres[0, 0] > 0.05 and centres[0, 1] < -0.05
    assert np.allclose(np.diff(centres[[0, 1], 0]), -0.10566, atol=1e-4)
    corners = marker1_plate_corners()
    assert np.allclose(np.abs(corners[:, :2]), 0.125) and np.allclose(corners[:, 2], 0.0051)


def test_home_view_is_upright_with_red_top_left() -> None:
    uv = projected_circle_centres(CAM, HOME_CAMERA, HOME_MARKER)
    assert uv[0, 0] < uv[1, 0] and uv[0, 1] < uv[3, 1]  # red left of its neighbour and above the other one
    assert np.allclose(uv[2], uv[1] + uv[3] - uv[0], atol=0.5)
    img = render_view(CAM, HOME_CAMERA, HOME_MARKER)
    u, v = np.rint(uv[0]).astype(int)
    assert tuple(img[v, u]) == (0, 0, 255)
    for u, v in np.rint(uv[1:]).astype(int):
        assert tuple(img[v, u]) == (255, 0, 0)
    origin = CAM.project(np.linalg.solve(HOME_CAMERA, HOME_MARKER)[:3, 3][None])[0][0]
    assert np.allclose(origin, (563.9, 457.45), atol=0.1)  # the lead's 458.1 includes the arm's 0.8 mrad tilt


# --------------------------------------------------------------------------- pixel-exact rendering


def test_one_texel_per_pixel_reproduces_the_texture_exactly() -> None:
    """At the depth where 1 mm is 1 px and a whole-pixel offset, every rendered pixel is a texture pixel."""
    f = CAM.fx
    z_face = f * 0.001  # 1 texture px per image px
    # texture column c lands at u = cx + (c - 124.5) + f·x0/z: pick x0 so that u = c + 388, v = r + 260
    x0 = (388 + 124.5 - CAM.cx) * z_face / f
    y0 = (260 + 124.5 - CAM.cy) * z_face / f
    T = marker_in_camera((x0, y0, z_face + 0.0051))
    img = render_view(CAM, EYE, T, background=(7, 7, 7))
    crop = img[260:510, 388:638].astype(int)
    assert np.abs(crop - marker1_texture()).max() <= 1
    assert (img[255:258, 388:638] == 7).all() and (img[260:510, 383:386] == 7).all()


def _edge_crossing(grey: np.ndarray, p: np.ndarray, n: np.ndarray) -> float:
    """Offset along ``n`` from ``p`` where the bilinearly sampled ``grey`` crosses 50 % [px]."""
    s = np.arange(-4.0, 4.01, 0.125)
    pts = p + s[:, None] * n
    mx = pts[:, 0].astype(np.float32).reshape(1, -1)
    my = pts[:, 1].astype(np.float32).reshape(1, -1)
    prof = cv2.remap(grey.astype(np.float32), mx, my, cv2.INTER_LINEAR).ravel() / 255.0
    k = int(np.flatnonzero(np.diff(np.sign(prof - 0.5)))[0])
    return float(s[k] + (0.5 - prof[k]) / (prof[k + 1] - prof[k]) * (s[k + 1] - s[k]))


@pytest.mark.parametrize("pose", [TILTED, marker_in_camera((-0.02, 0.01, 0.35), rotation("x", 0.6))])
def test_plate_corners_land_where_camera_project_puts_them(pose: np.ndarray) -> None:
    """Sub-pixel 50 % crossings along each rendered edge; their lines meet at the projected corners."""
    img = render_view(CAM, EYE, pose, background=(0, 0, 0))
    green = img[:, :, 1]
    corners = CAM.project(marker1_plate_corners() @ pose[:3, :3].T + pose[:3, 3])[0]
    centre = corners.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        if np.dot(centre - a, n) < 0:
            n = -n  # point the normal into the plate
        found = []
        for t in np.linspace(0.15, 0.85, 8):
            p = a + t * (b - a)
            off = _edge_crossing(green, p, n)
            assert abs(off) < 0.2, (k, t, off)
            found.append(p + off * n)
        q = np.array(found)
        # line through the crossings: point and direction by least squares
        mean = q.mean(axis=0)
        direction = np.linalg.svd(q - mean)[2][0]
        lines.append((mean, direction))
    for k in range(4):
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        s = np.linalg.solve(np.column_stack((d1, -d2)), p2 - p1)
        corner = p1 + s[0] * d1
        assert np.hypot(*(corner - corners[k])) < 0.3, (k, corner, corners[k])


def test_homography_maps_texture_points_like_camera_project() -> None:
    H = marker_homography(CAM, EYE, TILTED)
    cr = np.array([[0.0, 0.0], [249.0, 13.0], [70.0, 177.3], [124.5, 124.5]])
    h = (H @ np.column_stack((cr, np.ones(4))).T).T
    expected = CAM.project(texture_to_marker(cr) @ TILTED[:3, :3].T + TILTED[:3, 3])[0]
    assert np.allclose(h[:, :2] / h[:, 2:], expected, atol=1e-9)


# --------------------------------------------------------------------------- perspective bias


def test_ellipse_centres_match_a_dense_fit_of_the_projected_circle() -> None:
    geo = marker1_geometry()
    T = marker_in_camera((0.05, 0.04, 0.32), rotation("y", np.radians(40)))
    th = np.linspace(0.0, 2.0 * np.pi, 4000, endpoint=False)
    got = projected_ellipse_centres(CAM, EYE, T)
    for k in range(4):
        ring = geo.centres[k] + geo.radius * np.column_stack((np.cos(th), np.sin(th), 0.0 * th))
        uv = CAM.project(ring @ T[:3, :3].T + T[:3, 3])[0]
        (cu, cv), _, _ = cv2.fitEllipse(uv.astype(np.float32))
        assert np.hypot(cu - got[k, 0], cv - got[k, 1]) < 0.01
    bias = perspective_bias(CAM, EYE, T)
    assert np.hypot(*bias.T).max() > 3.0  # close and tilted: several pixels


def test_bias_vanishes_face_on_and_grows_with_tilt() -> None:
    face_on = marker_in_camera((0.0, 0.0, 0.5))
    assert np.abs(perspective_bias(CAM, EYE, face_on)).max() < 1e-9
    sizes = [
        np.hypot(*perspective_bias(CAM, EYE, marker_in_camera((0, 0, 0.5), rotation("x", a))).T).max()
        for a in (0.1, 0.3, 0.6)
    ]
    assert sizes[0] < sizes[1] < sizes[2]


def test_ellipse_centres_need_the_circles_in_front() -> None:
    behind = marker_in_camera((0.0, 0.0, -0.5))
    with pytest.raises(DepthError):
        projected_ellipse_centres(CAM, EYE, behind)


# --------------------------------------------------------------------------- edge cases and options


def test_plate_seen_from_behind_or_behind_the_camera_leaves_the_background() -> None:
    back = marker_in_camera((0.0, 0.0, 0.5), rotation("y", np.pi))
    assert (render_view(CAM, EYE, back, background=(1, 2, 3)) == (1, 2, 3)).all()
    behind = marker_in_camera((0.0, 0.0, -0.5), rotation("y", np.pi))  # faces the camera's back
    assert (render_view(CAM, EYE, behind, background=(1, 2, 3)) == (1, 2, 3)).all()
    edge_on = marker_in_camera((0.0, 0.0, 0.5), rotation("y", np.pi / 2))
    assert (render_view(CAM, EYE, edge_on, background=(1, 2, 3)) == (1, 2, 3)).all()


def test_plate_through_the_camera_plane_is_clipped_without_crashing() -> None:
    # tilted 80° about x and 2 cm ahead: half of the plate lies behind the camera
    T = marker_in_camera((0.0, 0.05, 0.02), rotation("x", np.radians(-80)))
    corners = marker1_plate_corners() @ T[:3, :3].T + T[:3, 3]
    assert (corners[:, 2] < 0).any() and (corners[:, 2] > 0).any()
    img = render_view(CAM, EYE, T, background=(0, 0, 0))
    drawn = img.max(axis=2) > 0
    assert drawn.any()
    # what is drawn is the front part: rays through drawn pixels hit the plate in front of the camera
    v, u = np.nonzero(drawn)
    pick = np.linspace(0, u.size - 1, 50).astype(int)
    rays = np.column_stack(((u[pick] - CAM.cx) / CAM.fx, (v[pick] - CAM.cy) / CAM.fy, np.ones(50)))
    n = T[:3, 2]
    p0 = T[:3, 3] + 0.0051 * n
    depth = (p0 @ n) / (rays @ n)
    assert (depth > 0).all()


def test_background_image_is_copied_and_out_is_used() -> None:
    bg = np.random.default_rng(0).integers(0, 256, (768, 1024, 3), dtype=np.uint8)
    keep = bg.copy()
    img = render_view(CAM, EYE, TILTED, background=bg)
    assert (bg == keep).all()
    assert (img[:5, :5] == bg[:5, :5]).all()
    out = np.zeros_like(bg)
    got = render_view(CAM, EYE, TILTED, background=bg, out=out)
    assert got is out and (out == img).all()


def test_noise_and_blur() -> None:
    grey = (100, 100, 100)
    far = marker_in_camera((0.0, 0.0, 50.0))  # a speck: the frame is nearly all background
    base = render_view(CAM, EYE, far, background=grey).astype(float)
    noisy = render_view(CAM, EYE, far, background=grey, noise_std=6.0, rng=3).astype(float)
    assert np.std(noisy - base) == pytest.approx(6.0, rel=0.05)
    assert abs(np.mean(noisy - base)) < 0.1
    again = render_view(CAM, EYE, far, background=grey, noise_std=6.0, rng=3)
    assert (again == noisy).all()
    other = render_view(CAM, EYE, far, background=grey, noise_std=6.0, rng=4)
    assert not (other == noisy).all()
    sharp = render_view(CAM, EYE, TILTED).astype(float)
    blurred = render_view(CAM, EYE, TILTED, blur_sigma=2.0).astype(float)
    assert np.abs(np.diff(blurred[:, :, 1], axis=1)).max() < 0.5 * np.abs(np.diff(sharp[:, :, 1], axis=1)).max()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"camera_pose": np.eye(3)}, "camera_pose"),
        ({"marker_pose": np.diag([1.0, 1.0, -1.0, 1.0])}, "rotation"),
        ({"background": (0, 0)}, "background"),
        ({"background": np.zeros((10, 10, 3), np.uint8)}, "background"),
        ({"out": np.zeros((768, 1024), np.uint8)}, "out"),
    ],
)
def test_bad_arguments_raise_shape_error(kwargs: dict, match: str) -> None:
    args = {"camera_pose": EYE, "marker_pose": TILTED, **kwargs}
    with pytest.raises(ShapeError, match=match):
        render_view(CAM, **args)


def test_a_blur_too_wide_and_an_out_image_opencv_cannot_draw_into_are_named() -> None:
    from qpservo.errors import RangeError
    from qpservo.vision.render import MAX_BLUR

    cam = Camera.from_fov(50.0, 1024, 768)
    T = np.eye(4)
    T[2, 3] = 0.5
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    with pytest.raises(RangeError, match="blur_sigma"):
        render_view(cam, np.eye(4), T, blur_sigma=MAX_BLUR * 2)  # OpenCV's cost grows with it: 35 s at 1000
    with pytest.raises(ShapeError, match="C-contiguous"):
        render_view(cam, np.eye(4), T, out=np.zeros((768, 2048, 3), np.uint8)[:, ::2])


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**400), 10**400), st.text(max_size=3), st.none()
    )
)
def test_check_blur_accepts_zero_to_max_blur_and_names_everything_else(value: object) -> None:
    from qpservo.errors import NonFiniteError, RangeError
    from qpservo.vision.render import MAX_BLUR, check_blur

    try:
        sigma = check_blur(value)  # type: ignore[arg-type]
    except (RangeError, NonFiniteError, ShapeError) as exc:
        assert "blur_sigma" in str(exc)
        return
    assert isinstance(sigma, float) and 0.0 <= sigma <= MAX_BLUR
