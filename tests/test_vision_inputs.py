"""Bad arguments to qpservo.vision: each a typed qpservo error naming the argument (issue 13, item 9).

The project's rule: a wrong type or shape is a `ShapeError`, a value out of range or an unknown
choice a `RangeError`, NaN or inf a `NonFiniteError`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from qpservo.camera import Camera
from qpservo.errors import NonFiniteError, QpservoError, RangeError, ShapeError
from qpservo.vision import (
    MarkerTracker,
    aruco_corners,
    aruco_texture,
    camera_from_marker,
    detect_aruco,
    detect_marker1,
    estimate_marker_pose,
    marker_homography,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
    refit_marker1,
    render_view,
    texture_to_marker,
)
from qpservo.vision.loop import VisionMeasurement

CAM = Camera.from_fov(50.0, 1024, 768)
EYE = np.eye(4)
FACING = np.eye(4)
FACING[:3, :3] = np.diag([-1.0, 1.0, -1.0])
FACING[2, 3] = 0.6
IMAGE = render_view(CAM, EYE, FACING)
FOUND = detect_marker1(IMAGE)
NAN, INF = float("nan"), float("inf")


def _detect(**kw: Any) -> Any:
    return detect_marker1(IMAGE, **kw)


def _refit(**kw: Any) -> Any:
    args = {"centres": FOUND.centres, "axes": FOUND.axes, **kw}
    return refit_marker1(IMAGE, args.pop("centres"), args.pop("axes"), **args)


def _render(**kw: Any) -> Any:
    args = {"camera": CAM, "camera_pose": EYE, "marker_pose": FACING, **kw}
    return render_view(args.pop("camera"), args.pop("camera_pose"), args.pop("marker_pose"), **args)


def _pose(**kw: Any) -> Any:
    args = {"camera": CAM, "centres": FOUND.centres, **kw}
    return estimate_marker_pose(args.pop("camera"), args.pop("centres"), **args)


def _vision(**kw: Any) -> Any:
    args = {"camera": CAM, **kw}
    return VisionMeasurement(args.pop("camera"), **args)


CASES: list[tuple[str, Callable[..., Any], dict[str, Any], type[QpservoError], str]] = [
    # detect_marker1
    ("detect min_radius str", _detect, {"min_radius": "10"}, ShapeError, "min_radius"),
    ("detect min_radius None", _detect, {"min_radius": None}, ShapeError, "min_radius"),
    ("detect min_radius nan", _detect, {"min_radius": NAN}, NonFiniteError, "min_radius"),
    ("detect min_radius inf", _detect, {"min_radius": INF}, NonFiniteError, "min_radius"),
    ("detect min_radius small", _detect, {"min_radius": 1.0}, RangeError, "min_radius"),
    ("detect min_contrast str", _detect, {"min_contrast": "10"}, ShapeError, "min_contrast"),
    ("detect min_contrast nan", _detect, {"min_contrast": NAN}, NonFiniteError, "min_contrast"),
    ("detect min_contrast negative", _detect, {"min_contrast": -1.0}, RangeError, "min_contrast"),
    ("detect min_contrast above 255", _detect, {"min_contrast": 300}, RangeError, "min_contrast"),
    ("detect downsample 3", _detect, {"downsample": 3}, RangeError, "downsample"),
    ("detect downsample str", _detect, {"downsample": "4"}, ShapeError, "downsample"),
    ("detect downsample float", _detect, {"downsample": 2.0}, ShapeError, "downsample"),
    ("detect downsample bool", _detect, {"downsample": True}, ShapeError, "downsample"),
    ("detect roi str", _detect, {"roi": "everything"}, ShapeError, "roi"),
    ("detect roi short", _detect, {"roi": (0, 0, 10)}, ShapeError, "roi"),
    ("detect roi str entry", _detect, {"roi": (0, 0, "10", 10)}, ShapeError, "roi"),
    ("detect roi negative", _detect, {"roi": (0, 0, -5, 10)}, RangeError, "roi"),
    ("detect roi nan", _detect, {"roi": (0, 0, NAN, 10)}, NonFiniteError, "roi"),
    # refit_marker1
    ("refit centres shape", _refit, {"centres": FOUND.centres[:3]}, ShapeError, "centres"),
    ("refit centres nan", _refit, {"centres": np.full((4, 2), NAN)}, NonFiniteError, "centres"),
    ("refit axes negative", _refit, {"axes": -FOUND.axes}, RangeError, "axes"),
    ("refit motion str", _refit, {"motion": "0.3"}, ShapeError, "motion"),
    ("refit motion negative", _refit, {"motion": -0.1}, RangeError, "motion"),
    ("refit min_contrast nan", _refit, {"min_contrast": NAN}, NonFiniteError, "min_contrast"),
    # MarkerTracker
    ("tracker margin str", MarkerTracker, {"margin": "0.5"}, ShapeError, "margin"),
    ("tracker margin nan", MarkerTracker, {"margin": NAN}, NonFiniteError, "margin"),
    ("tracker margin zero", MarkerTracker, {"margin": 0.0}, RangeError, "margin"),
    ("tracker refit str", MarkerTracker, {"refit": "yes"}, ShapeError, "refit"),
    ("tracker downsample 3", MarkerTracker, {"downsample": 3}, RangeError, "downsample"),
    ("tracker min_radius None", MarkerTracker, {"min_radius": None}, ShapeError, "min_radius"),
    ("tracker min_contrast str", MarkerTracker, {"min_contrast": "10"}, ShapeError, "min_contrast"),
    ("tracker min_contrast nan", MarkerTracker, {"min_contrast": NAN}, NonFiniteError, "min_contrast"),
    # estimate_marker_pose
    ("pose camera None", _pose, {"camera": None}, ShapeError, "camera"),
    ("pose centres shape", _pose, {"centres": FOUND.centres[:3]}, ShapeError, "centres"),
    ("pose centres nan", _pose, {"centres": np.full((4, 2), NAN)}, NonFiniteError, "centres"),
    ("pose iterations float", _pose, {"iterations": 1.5}, ShapeError, "iterations"),
    ("pose iterations str", _pose, {"iterations": "3"}, ShapeError, "iterations"),
    ("pose iterations negative", _pose, {"iterations": -1}, RangeError, "iterations"),
    # render_view and the projections
    ("render camera None", _render, {"camera": None}, ShapeError, "camera"),
    ("render camera without image", _render, {"camera": Camera.normalized()}, RangeError, "camera"),
    ("render blur negative", _render, {"blur_sigma": -1.0}, RangeError, "blur_sigma"),
    ("render blur nan", _render, {"blur_sigma": NAN}, NonFiniteError, "blur_sigma"),
    ("render blur str", _render, {"blur_sigma": "1"}, ShapeError, "blur_sigma"),
    ("render noise negative", _render, {"noise_std": -2.0}, RangeError, "noise_std"),
    ("render background value", _render, {"background": (0, 0, 300)}, RangeError, "background"),
    ("render background str", _render, {"background": "grey"}, ShapeError, "background"),
    ("render background short", _render, {"background": (0, 0)}, ShapeError, "background"),
    ("render rng str", _render, {"rng": "seed", "noise_std": 1.0}, ShapeError, "rng"),
    ("render rng negative", _render, {"rng": -1, "noise_std": 1.0}, RangeError, "rng"),
    ("render texture", _render, {"texture": np.zeros((10, 10, 3), np.uint8)}, ShapeError, "texture"),
    ("render pose shape", _render, {"camera_pose": np.eye(3)}, ShapeError, "camera_pose"),
    ("render pose nan", _render, {"marker_pose": np.full((4, 4), NAN)}, NonFiniteError, "marker_pose"),
    ("ellipse centres camera", lambda **kw: projected_ellipse_centres(None, EYE, FACING), {}, ShapeError, "camera"),  # type: ignore[arg-type]
    ("circle centres camera", lambda **kw: projected_circle_centres("cam", EYE, FACING), {}, ShapeError, "camera"),  # type: ignore[arg-type]
    ("bias camera", lambda **kw: perspective_bias(None, EYE, FACING), {}, ShapeError, "camera"),  # type: ignore[arg-type]
    ("homography camera", lambda **kw: marker_homography(None, EYE, FACING), {}, ShapeError, "camera"),  # type: ignore[arg-type]
    ("camera_from_marker shape", lambda **kw: camera_from_marker(EYE, np.eye(3)), {}, ShapeError, "marker_pose"),
    ("texture_to_marker shape", lambda **kw: texture_to_marker([[1.0, 2.0, 3.0]]), {}, ShapeError, "pixels"),
    ("texture_to_marker nan", lambda **kw: texture_to_marker([[NAN, 2.0]]), {}, NonFiniteError, "pixels"),
    # ArUco
    ("aruco id str", aruco_texture, {"marker_id": "3"}, ShapeError, "marker_id"),
    ("aruco id float", aruco_texture, {"marker_id": 1.5}, ShapeError, "marker_id"),
    ("aruco id negative", aruco_texture, {"marker_id": -1}, RangeError, "marker_id"),
    ("aruco id too big", aruco_texture, {"marker_id": 999}, RangeError, "marker_id"),
    ("aruco dictionary unknown", aruco_texture, {"dictionary": "DICT_NOPE"}, RangeError, "dictionary"),
    ("aruco dictionary type", aruco_texture, {"dictionary": 123}, ShapeError, "dictionary"),
    ("aruco side str", aruco_texture, {"side_px": "100"}, ShapeError, "side_px"),
    ("aruco side small", aruco_texture, {"side_px": 10}, RangeError, "side_px"),
    ("aruco corners side", aruco_corners, {"side_px": 300}, RangeError, "side_px"),
    ("detect_aruco id str", lambda **kw: detect_aruco(IMAGE, **kw), {"marker_id": "0"}, ShapeError, "marker_id"),
    ("detect_aruco id negative", lambda **kw: detect_aruco(IMAGE, **kw), {"marker_id": -1}, RangeError, "marker_id"),
    ("detect_aruco dictionary", lambda **kw: detect_aruco(IMAGE, **kw), {"dictionary": 5}, ShapeError, "dictionary"),
    ("detect_aruco image", lambda **kw: detect_aruco(np.zeros((8, 8, 4), np.uint8)), {}, ShapeError, "image"),
    # VisionMeasurement
    ("vision camera None", _vision, {"camera": None}, ShapeError, "camera"),
    ("vision camera without image", _vision, {"camera": Camera.normalized()}, RangeError, "camera"),
    ("vision policy", _vision, {"policy": "guess"}, RangeError, "policy"),
    ("vision max_predicted negative", _vision, {"max_predicted": -1}, RangeError, "max_predicted"),
    ("vision max_predicted float", _vision, {"max_predicted": 2.5}, ShapeError, "max_predicted"),
    ("vision max_predicted str", _vision, {"max_predicted": "5"}, ShapeError, "max_predicted"),
    ("vision max_predicted bool", _vision, {"max_predicted": True}, ShapeError, "max_predicted"),
    ("vision tracking str", _vision, {"tracking": "yes"}, ShapeError, "tracking"),
    ("vision estimate_depth int", _vision, {"estimate_depth": 1}, ShapeError, "estimate_depth"),
    ("vision blur negative", _vision, {"blur_sigma": -1.0}, RangeError, "blur_sigma"),
    ("vision noise nan", _vision, {"noise_std": NAN}, NonFiniteError, "noise_std"),
    ("vision seed negative", _vision, {"seed": -1}, RangeError, "seed"),
    ("vision seed str", _vision, {"seed": "a"}, ShapeError, "seed"),
    ("vision marker", _vision, {"marker": "qr"}, RangeError, "marker"),
    ("vision aruco_id str", _vision, {"aruco_id": "0"}, ShapeError, "aruco_id"),
    ("vision aruco_id too big", _vision, {"marker": "aruco", "aruco_id": 50}, RangeError, "marker_id"),
    ("vision background", _vision, {"background": (1, 2)}, ShapeError, "background"),
]


@pytest.mark.parametrize(("call", "kwargs", "error", "name"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_raises_a_typed_error_naming_it(
    call: Callable[..., Any], kwargs: dict[str, Any], error: type[QpservoError], name: str
) -> None:
    with pytest.raises(error, match=name) as info:
        call(**kwargs)
    assert type(info.value) is error  # not merely a subclass or a sibling through ValueError
    assert isinstance(info.value, ValueError)  # the qpservo argument errors are ValueErrors too


def test_good_values_of_the_same_arguments_are_accepted() -> None:
    """The boundaries of the checks: numpy numbers, 0 contrast, zero motion, max_predicted 0."""
    det = detect_marker1(IMAGE, min_radius=np.float32(10.0), min_contrast=0, downsample=np.int64(2))
    assert np.abs(det.centres - FOUND.centres).max() < 0.05
    refit_marker1(IMAGE, FOUND.centres, FOUND.axes, motion=0.0, min_contrast=200)
    MarkerTracker(margin=np.float64(0.5), refit=np.bool_(False))
    assert estimate_marker_pose(CAM, FOUND.centres, iterations=np.int32(0)).depths.shape == (4,)
    assert VisionMeasurement(CAM, max_predicted=0, seed=np.uint8(3)).max_predicted == 0
    render_view(CAM, EYE, FACING, background=np.array([1, 2, 3]), rng=np.random.default_rng(0), noise_std=1)
