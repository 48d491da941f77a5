"""Speed and accuracy of the vision pipeline: rendering, Marker1 detection, tracking, damaged frames.

    python -m benchmarks.vision [--quick] [--frames 300] [--repeat 200] [--damaged-poses 40]
                                [--degraded-frames 100] [--only SECTIONS] [--json PATH]

* Rendering: ``render_view`` time over random poses.
* Detection, full frame: ``detect_marker1`` time on rendered frames and on the real photos (median,
  p99), and on the photos with a ``MarkerTracker`` searching near the last detection (ROI).
* Tracking a moving marker: ``MarkerTracker.update`` time per frame along a rendered sweep.
* Accuracy on rendered frames (distance 0.3-1.0 m, tilt up to 40°, any spin about the view axis,
  clean and with blur/noise): detected centres against the exact image-ellipse centres, against the
  projections of the 3-D centres (the difference is the perspective bias, reported too), and
  against the projections once ``estimate_marker_pose`` has removed the bias.
* Accuracy on the real photos against their hand-checked labels.
* Damaged frames (``damaged``): one circle of a rendered view 2-30 % covered by a grey, white,
  plate-coloured or black patch (a straight edge, a small or a large disc, a corner, a stripe, a
  soft glare spot), half of them blurred; each frame through ``detect_marker1`` and through
  ``refit_marker1`` around the clean frame's centres. Counted: correct (within 1.5 px of the exact
  ellipse centres), ``MarkerNotFound``, and silently wrong.
* Degraded frames (``degraded``): clean, blur σ 0.5-2.5 px, noise σ 3-12, JPEG quality 5-20,
  exposure ×0.2-0.6 and ×1.5-5, at 0.3-2.0 m and tilts up to 60°; the same counts, and the
  detector's edge measures on the frames found (largest ``fit_rms`` and ``edge_deviation``,
  smallest ``arc_coverage``) against its thresholds.

Uses qpservo's public API only.  Timings are wall-clock on this machine, after a warm-up.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from benchmarks.common import environment
from qpservo.camera import Camera
from qpservo.errors import MarkerNotFound
from qpservo.vision import (
    Detection,
    MarkerTracker,
    detect_marker1,
    estimate_marker_pose,
    marker1_geometry,
    marker1_plate_corners,
    marker_homography,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
    refit_marker1,
    render_view,
)

ROOT = Path(__file__).resolve().parents[1]
PHOTOS = ROOT / "tests" / "data" / "photos"
EYE = np.eye(4)
#: Marker facing the camera (as at the PA10's Home): Marker x → camera −x, y → y, z → −z.
FACING = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _in_view(camera: Camera, T: np.ndarray, margin: float = 4.0) -> bool:
    corners = marker1_plate_corners() @ T[:3, :3].T + T[:3, 3]
    return bool((corners[:, 2] > 0.05).all() and camera.in_image(camera.project(corners)[0], margin=margin).all())


def random_pose(
    camera: Camera, rng: np.random.Generator, *, distance: tuple[float, float] = (0.3, 1.0), max_tilt_deg: float = 40.0
) -> np.ndarray:
    """A camera-from-Marker pose with the whole plate in view (the camera is the world frame)."""
    while True:
        d = rng.uniform(*distance)
        tilt = rng.uniform(0.0, np.radians(max_tilt_deg))
        tilt_dir = rng.uniform(0.0, 2.0 * np.pi)
        spin = rng.uniform(-np.pi, np.pi)
        T = np.eye(4)
        R_tilt = _axis_angle(np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0]), tilt)
        T[:3, :3] = R_tilt @ _axis_angle(np.array([0.0, 0.0, 1.0]), spin) @ FACING
        T[:3, 3] = (0.0, 0.0, d)
        if not _in_view(camera, T):
            continue
        uv = camera.project(marker1_plate_corners() @ T[:3, :3].T + T[:3, 3])[0]
        room = (
            uv[:, 0].min() - 5.0,
            camera.width - 6.0 - uv[:, 0].max(),
            uv[:, 1].min() - 5.0,
            camera.height - 6.0 - uv[:, 1].max(),
        )
        S = T.copy()
        S[0, 3] += rng.uniform(-room[0], room[1]) * 0.9 * d / camera.fx
        S[1, 3] += rng.uniform(-room[2], room[3]) * 0.9 * d / camera.fy
        if _in_view(camera, S):
            return S


def _stats_ms(seconds: list[float] | np.ndarray) -> dict[str, float]:
    t = np.asarray(seconds) * 1e3
    return {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)), "n": int(t.size)}


def _stats_px(err: np.ndarray) -> dict[str, float]:
    e = np.asarray(err).ravel()
    return {"median_px": float(np.median(e)), "p99_px": float(np.percentile(e, 99)), "max_px": float(e.max())}


def _time(fn: Any, repeat: int) -> list[float]:
    fn()  # warm-up
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_rendered(camera: Camera, frames: int, seed: int) -> dict[str, Any]:
    """Render and detection time and accuracy on random poses, clean and degraded."""
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for label, blur, noise in (("clean", 0.0, 0.0), ("blur1_noise5", 1.0, 5.0)):
        t_render, t_detect = [], []
        err_ellipse, err_raw, err_corrected, bias, failures = [], [], [], [], 0
        for k in range(frames):
            T = random_pose(camera, rng)
            t0 = time.perf_counter()
            img = render_view(camera, EYE, T, blur_sigma=blur, noise_std=noise, rng=k)
            t_render.append(time.perf_counter() - t0)
            try:
                det = detect_marker1(img)
            except MarkerNotFound:
                failures += 1
                continue
            t_detect.append(det.elapsed)
            truth = projected_circle_centres(camera, EYE, T)
            err_ellipse.append(np.hypot(*(det.centres - projected_ellipse_centres(camera, EYE, T)).T))
            err_raw.append(np.hypot(*(det.centres - truth).T))
            bias.append(np.hypot(*perspective_bias(camera, EYE, T).T))
            est = estimate_marker_pose(camera, det.centres)
            err_corrected.append(np.hypot(*(est.centres - truth).T))
        out[label] = {
            "frames": frames,
            "failures": failures,
            "render": _stats_ms(t_render),
            "detect_full_frame": _stats_ms(t_detect),
            "error_vs_ellipse_centre": _stats_px(np.array(err_ellipse)),
            "error_vs_projected_centre_raw": _stats_px(np.array(err_raw)),
            "perspective_bias": _stats_px(np.array(bias)),
            "error_vs_projected_centre_bias_removed": _stats_px(np.array(err_corrected)),
        }
    return out


def bench_tracking(camera: Camera, frames: int) -> dict[str, Any]:
    """A marker sweeping across the view at 0.6 m, turning and tilting; tracker time per frame."""
    tracker = MarkerTracker()
    times, roi_times, errors = [], [], []
    imgs, poses = [], []
    for k in range(frames):
        s = k / max(frames - 1, 1)
        T = np.eye(4)
        T[:3, :3] = (
            _axis_angle(np.array([1.0, 0.3, 0.0]), np.radians(25.0 * np.sin(2 * np.pi * s)))
            @ _axis_angle(np.array([0.0, 0.0, 1.0]), 0.8 * s)
            @ FACING
        )
        T[:3, 3] = (0.12 * np.sin(2 * np.pi * s), 0.06 * np.cos(2 * np.pi * s), 0.6 + 0.1 * s)
        imgs.append(render_view(camera, EYE, T))
        poses.append(T)
    for img, T in zip(imgs, poses, strict=True):
        before = tracker.refits
        t0 = time.perf_counter()
        det = tracker.update(img)
        dt = time.perf_counter() - t0
        times.append(dt)
        if tracker.refits > before:
            roi_times.append(dt)
        errors.append(np.hypot(*(det.centres - projected_ellipse_centres(camera, EYE, T)).T))
    return {
        "frames": frames,
        "refits": tracker.refits,
        "roi_hits": tracker.roi_hits,
        "full_searches": tracker.full_searches,
        "update": _stats_ms(times),
        "update_refit_only": _stats_ms(roi_times) if roi_times else None,
        "error_vs_ellipse_centre": _stats_px(np.array(errors)),
    }


def bench_photos(photos: Path, repeat: int) -> dict[str, Any] | None:
    """Per photo: error against the labels, full-frame and ROI detection time."""
    labels_path = photos / "labels.json"
    if not labels_path.is_file():
        return None
    labels = json.loads(labels_path.read_text())["images"]
    out: dict[str, Any] = {}
    all_full, all_roi, all_refit = [], [], []
    for entry in labels:
        img = cv2.imread(str(photos / entry["file"]), cv2.IMREAD_COLOR)
        name = Path(entry["file"]).name
        try:
            det = detect_marker1(img)
        except MarkerNotFound as exc:
            out[name] = {"found": False, "why": str(exc)}
            continue
        err = np.hypot(*(det.centres - np.array(entry["centres"])).T)
        full = _time(lambda img=img: detect_marker1(img), repeat)
        tracker = MarkerTracker()
        tracker.update(img)
        refit = _time(lambda img=img, tracker=tracker: tracker.update(img), repeat)
        region = MarkerTracker(refit=False)
        region.update(img)
        roi = _time(lambda img=img, region=region: region.update(img), repeat)
        all_refit += refit
        all_full += full
        all_roi += roi
        out[name] = {
            "found": True,
            "error_px": [round(float(e), 3) for e in err],
            "max_error_px": float(err.max()),
            "radius_minus_label_px": [round(float(r - lr), 2) for r, lr in zip(det.radii, entry["radii"], strict=True)],
            "fit_rms_px": [round(float(r), 3) for r in det.fit_rms],
            "detect_full_frame": _stats_ms(full),
            "detect_roi": _stats_ms(roi),
            "detect_refit": _stats_ms(refit),
            "roi": list(region.search_region() or ()),
        }
    out["all"] = {
        "detect_full_frame": _stats_ms(all_full),
        "detect_roi": _stats_ms(all_roi),
        "detect_refit": _stats_ms(all_refit),
    }
    return out


BIAS_DISTANCES = (0.3, 0.5, 1.0)
BIAS_TILTS_DEG = (10.0, 20.0, 40.0)


def bias_table(camera: Camera) -> dict[str, dict[str, float]]:
    """Perspective bias [px] of the worst circle, plate centred and facing, tilted about the camera x axis.

    Keys: distance [m] → tilt [deg] → bias; plus the Home-like pose (0.5 m, no tilt).
    """
    table: dict[str, dict[str, float]] = {}
    for d in (*BIAS_DISTANCES,):
        row: dict[str, float] = {}
        for tilt in (0.0, *BIAS_TILTS_DEG):
            T = np.eye(4)
            T[:3, :3] = _axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(tilt)) @ FACING
            T[:3, 3] = (0.0, 0.0, d)
            row[f"{tilt:g}"] = float(np.hypot(*perspective_bias(camera, EYE, T).T).max())
        table[f"{d:g}"] = row
    return table


#: BGR colours of the occluding patches: grey, white (glare), the plate's own green, black.
DAMAGE_COLOURS: dict[str, tuple[int, int, int]] = {
    "grey": (128, 128, 128),
    "white": (255, 255, 255),
    "plate": (0, 255, 0),
    "black": (0, 0, 0),
}
DAMAGE_SHAPES = ("bar", "disc", "crescent", "corner", "stripe", "glare")
DAMAGE_COVERAGES = (0.02, 0.04, 0.06, 0.08, 0.10, 0.15, 0.20, 0.30)
WRONG_PX = 1.5  # a detection farther than this from the exact ellipse centres is silently wrong [px]


def _patch_alpha(shape: str, x: np.ndarray, y: np.ndarray, r: float, t: float, offset: float) -> np.ndarray:
    """Opacity (0..1) of a patch grown by ``t`` in 0..1; ``x`` points from the circle's centre to the patch."""
    if shape == "bar":  # a straight edge cutting a chord
        return ((x >= r * (1.0 - 2.0 * t)) & (np.abs(y) <= 1.3 * r)).astype(float)
    if shape in ("disc", "crescent"):  # a disc coming in from outside: a finger tip, or a large object
        rad = (0.6 if shape == "disc" else 3.0) * r
        return (((x - (r + rad - 2.0 * t * rad)) ** 2 + y**2) <= rad * rad).astype(float)
    if shape == "corner":  # the corner of a square poking in
        tip = r * (1.2 - 2.2 * t)
        return (x - tip >= np.abs(y)).astype(float)
    if shape == "stripe":  # a cable across the circle, ``offset`` radii off its centre
        return (np.abs(y - offset * r) <= t * r).astype(float)
    if shape == "glare":  # a soft bright spot
        s = 0.35 * r
        return np.clip(1.6 * np.exp(-((x - (r + 2.0 * s - 4.0 * t * s)) ** 2 + y**2) / (2.0 * s * s)), 0.0, 1.0)
    raise ValueError(f"shape: expected one of {DAMAGE_SHAPES}, got {shape!r}")


def occlude(
    image: np.ndarray,
    camera: Camera,
    camera_pose: np.ndarray,
    marker_pose: np.ndarray,
    circle: int,
    *,
    shape: str,
    direction: float,
    coverage: float,
    colour: tuple[int, int, int],
    offset: float = 0.0,
) -> tuple[np.ndarray, float]:
    """A copy of ``image`` with a patch over ``coverage`` of circle ``circle``'s area.

    Parameters
    ----------
    image
        ``(H, W, 3)`` uint8 BGR rendered view of the marker at ``marker_pose``.
    camera, camera_pose, marker_pose
        As given to ``render_view``.
    circle
        Which circle (0 red, then clockwise).
    shape
        One of `DAMAGE_SHAPES`.
    direction
        Direction [rad] in the image from the circle's centre towards the patch.
    coverage
        Fraction of the circle's area to cover (where the patch is at least half opaque).
    colour
        The patch's BGR colour.
    offset
        A stripe's distance from the circle's centre [radii].

    Returns
    -------
    image
        The damaged copy.
    coverage
        The fraction covered (within about 0.5 % of the one asked for, when the shape can reach it).

    The patch stays within 1.7 radii of the circle's centre, on the plate (whose edge is 1.97 radii
    away): a patch that cuts the plate's green ring is refused before any ellipse check.
    """
    geo = marker1_geometry()
    c0, r0 = geo.texture_centres[circle]
    rho = geo.texture_radii[circle]
    Q = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [-c0, -r0, c0 * c0 + r0 * r0 - rho * rho]])
    Hi = np.linalg.inv(marker_homography(camera, camera_pose, marker_pose))
    C = Hi.T @ Q @ Hi
    centre = projected_ellipse_centres(camera, camera_pose, marker_pose)[circle]
    level = -(C[2, 2] + C[:2, 2] @ centre)
    axes = 1.0 / np.sqrt(np.linalg.eigvalsh(C[:2, :2] / level))
    r = float(np.sqrt(axes[0] * axes[1]))
    half = int(np.ceil(2.0 * axes.max())) + 2
    h, w = image.shape[:2]
    x0, y0 = max(int(centre[0]) - half, 0), max(int(centre[1]) - half, 0)
    x1, y1 = min(int(centre[0]) + half + 1, w), min(int(centre[1]) + half + 1, h)
    v, u = np.mgrid[y0:y1, x0:x1].astype(np.float64)
    du, dv = u - centre[0], v - centre[1]
    inside = (C[0, 0] * du * du + 2.0 * C[0, 1] * du * dv + C[1, 1] * dv * dv + level * -1.0) * np.sign(level) < 0.0
    area = max(int(inside.sum()), 1)
    c, s = np.cos(direction), np.sin(direction)
    x, y = du * c + dv * s, dv * c - du * s
    reach = (du * du + dv * dv) <= (1.7 * r) ** 2
    lo, hi = 0.0, 1.0
    for _ in range(16):  # bisect the patch's growth for the wanted coverage
        mid = 0.5 * (lo + hi)
        got = ((_patch_alpha(shape, x, y, r, mid, offset) >= 0.5) & reach & inside).sum() / area
        lo, hi = (mid, hi) if got < coverage else (lo, mid)
    alpha = _patch_alpha(shape, x, y, r, hi, offset) * reach
    out = image.copy()
    crop = out[y0:y1, x0:x1].astype(np.float64)
    crop += alpha[..., None] * (np.asarray(colour, dtype=np.float64) - crop)
    out[y0:y1, x0:x1] = np.clip(np.rint(crop), 0, 255).astype(np.uint8)
    return out, float(((alpha >= 0.5) & inside).sum() / area)


def _outcome(fn: Any, truth: np.ndarray) -> tuple[str, float]:
    """``("correct" | "not_found" | "wrong", error [px])`` of one detection call."""
    try:
        det = fn()
    except MarkerNotFound:
        return "not_found", float("nan")
    err = float(np.hypot(*(det.centres - truth).T).max())
    return ("correct" if err <= WRONG_PX else "wrong"), err


def bench_damaged(camera: Camera, poses: int, seed: int) -> dict[str, Any]:
    """One circle partly covered: correct / MarkerNotFound / silently wrong, by the full search and the refit."""
    rng = np.random.default_rng(seed)
    counts: dict[str, dict[str, dict[str, int]]] = {
        path: {c: {"correct": 0, "not_found": 0, "wrong": 0} for c in DAMAGE_COLOURS} for path in ("detect", "refit")
    }
    worst, wrong_cases, frames = 0.0, [], 0
    t0 = time.perf_counter()
    for _ in range(poses):
        T = random_pose(camera, rng, distance=(0.3, 1.5), max_tilt_deg=45.0)
        clean = render_view(camera, EYE, T)
        truth = projected_ellipse_centres(camera, EYE, T)
        try:
            last = detect_marker1(clean)
        except MarkerNotFound:
            continue
        for shape in DAMAGE_SHAPES:
            k, phi, offset = int(rng.integers(4)), float(rng.uniform(0.0, 2.0 * np.pi)), float(rng.uniform(-0.9, 0.9))
            for name, colour in DAMAGE_COLOURS.items():
                for coverage in DAMAGE_COVERAGES:
                    img, _ = occlude(
                        clean,
                        camera,
                        EYE,
                        T,
                        k,
                        shape=shape,
                        direction=phi,
                        coverage=coverage,
                        colour=colour,
                        offset=offset,
                    )
                    if rng.random() < 0.5:
                        img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.5, 1.2))), dtype=np.uint8)
                    frames += 1
                    for path, fn in (
                        ("detect", lambda img=img: detect_marker1(img)),
                        ("refit", lambda img=img, last=last: refit_marker1(img, last.centres, last.axes)),
                    ):
                        outcome, err = _outcome(fn, truth)
                        counts[path][name][outcome] += 1
                        if outcome == "correct":
                            worst = max(worst, err)
                        elif outcome == "wrong" and len(wrong_cases) < 20:
                            wrong_cases.append(
                                {"path": path, "shape": shape, "colour": name, "coverage": coverage, "error_px": err}
                            )
    totals = {
        path: {o: sum(c[o] for c in by_colour.values()) for o in ("correct", "not_found", "wrong")}
        for path, by_colour in counts.items()
    }
    return {
        "poses": poses,
        "frames": frames,
        "shapes": list(DAMAGE_SHAPES),
        "coverages": list(DAMAGE_COVERAGES),
        "counts": counts,
        "totals": totals,
        "worst_correct_error_px": worst,
        "wrong_cases": wrong_cases,
        "seconds": time.perf_counter() - t0,
    }


DEGRADATIONS = ("clean", "blur", "noise", "jpeg", "dark", "bright")


def _degrade(img: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    if kind == "jpeg":
        quality = int(rng.integers(5, 21))
        return np.asarray(cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], 1))
    if kind in ("dark", "bright"):
        gain = rng.uniform(0.2, 0.6) if kind == "dark" else rng.uniform(1.5, 5.0)
        return np.clip(img.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return img


def bench_degraded(camera: Camera, frames: int, seed: int) -> dict[str, Any]:
    """Blur, noise, JPEG and exposure: counts, and the detector's edge measures on the frames found."""
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for kind in DEGRADATIONS:
        found: list[Detection] = []
        tally = {"correct": 0, "not_found": 0, "wrong": 0}
        for k in range(frames):
            T = random_pose(camera, rng, distance=(0.3, 2.0), max_tilt_deg=60.0)
            blur = float(rng.uniform(0.5, 2.5)) if kind == "blur" else 0.0
            noise = float(rng.uniform(3.0, 12.0)) if kind == "noise" else 0.0
            img = _degrade(render_view(camera, EYE, T, blur_sigma=blur, noise_std=noise, rng=k), kind, rng)
            truth = projected_ellipse_centres(camera, EYE, T)
            try:
                det = detect_marker1(img)
            except MarkerNotFound:
                tally["not_found"] += 1
                continue
            err = float(np.hypot(*(det.centres - truth).T).max())
            tally["correct" if err <= WRONG_PX else "wrong"] += 1
            found.append(det)
        edges = {
            "fit_rms_max_px": max((float(d.fit_rms.max()) for d in found), default=float("nan")),
            "edge_deviation_max_px": max((float(d.edge_deviation.max()) for d in found), default=float("nan")),
            "arc_coverage_min": min((float(d.arc_coverage.min()) for d in found), default=float("nan")),
        }
        out[kind] = {"frames": frames, **tally, **edges}
    return out


def _print_damaged(d: dict[str, Any]) -> None:
    print(
        f"\ndamaged frames: {d['frames']} frames over {d['poses']} poses (0.3-1.5 m, tilt <= 45 deg), one circle "
        f"{d['coverages'][0]:.0%}-{d['coverages'][-1]:.0%} covered; shapes {', '.join(d['shapes'])}; "
        f"half blurred; {d['seconds']:.0f} s"
    )
    print(f"  {'path':7s} {'patch':6s} {'correct':>8s} {'MarkerNotFound':>15s} {'silently wrong':>15s}")
    for path, by_colour in d["counts"].items():
        for colour, c in by_colour.items():
            print(f"  {path:7s} {colour:6s} {c['correct']:8d} {c['not_found']:15d} {c['wrong']:15d}")
        t = d["totals"][path]
        print(f"  {path:7s} {'all':6s} {t['correct']:8d} {t['not_found']:15d} {t['wrong']:15d}")
    print(
        f"  worst error of a correct detection: {d['worst_correct_error_px']:.2f} px (silently wrong: > {WRONG_PX} px)"
    )
    for case in d["wrong_cases"]:
        print(f"  WRONG: {case}")


def _print_degraded(d: dict[str, Any]) -> None:
    print("\ndegraded frames (0.3-2.0 m, tilt <= 60 deg): counts, and edge measures of the frames found")
    print(
        f"  {'condition':9s} {'frames':>6s} {'correct':>8s} {'not found':>10s} {'wrong':>6s}"
        f" {'fit_rms max':>12s} {'edge dev. max':>14s} {'arc cov. min':>13s}"
    )
    for kind, r in d.items():
        print(
            f"  {kind:9s} {r['frames']:6d} {r['correct']:8d} {r['not_found']:10d} {r['wrong']:6d}"
            f" {r['fit_rms_max_px']:9.2f} px {r['edge_deviation_max_px']:11.2f} px {r['arc_coverage_min']:12.0%}"
        )
    print("  thresholds: fit_rms <= 0.8 px, edge deviation <= 1.2 px, arc coverage >= 80 %")


def _print_rendered(rendered: dict[str, Any]) -> None:
    for label, r in rendered.items():
        print(f"\nrendered frames, {label}: {r['frames']} poses (0.3-1.0 m, tilt ≤ 40°), {r['failures']} not found")
        print(f"  render            median {r['render']['median_ms']:.2f} ms   p99 {r['render']['p99_ms']:.2f} ms")
        d = r["detect_full_frame"]
        print(f"  detect full frame median {d['median_ms']:.2f} ms   p99 {d['p99_ms']:.2f} ms")
        for key, text in (
            ("error_vs_ellipse_centre", "error vs ellipse centre        "),
            ("perspective_bias", "perspective bias              "),
            ("error_vs_projected_centre_raw", "error vs projected centre     "),
            ("error_vs_projected_centre_bias_removed", "  ... bias removed (pose est.)"),
        ):
            e = r[key]
            print(f"  {text} median {e['median_px']:.3f}  p99 {e['p99_px']:.3f}  max {e['max_px']:.3f} px")


def _print_bias(table: dict[str, dict[str, float]]) -> None:
    print("\nperspective bias of the worst circle [px], plate centred, tilted about the camera x axis:")
    print("  distance " + "".join(f"  tilt {t:>4g}°" for t in (0.0, *BIAS_TILTS_DEG)))
    for d, row in table.items():
        print(f"  {d:>6s} m " + "".join(f"  {v:9.3f}" for v in row.values()))


def _print_tracking(t: dict[str, Any]) -> None:
    print(
        f"\ntracking a moving marker: {t['frames']} frames: {t['refits']} refitted near the prediction, "
        f"{t['roi_hits']} found in the search region, {t['full_searches']} full searches"
    )
    print(
        f"  update median {t['update']['median_ms']:.2f} ms   p99 {t['update']['p99_ms']:.2f} ms;"
        f"  error max {t['error_vs_ellipse_centre']['max_px']:.3f} px"
    )


def _print_photos(photos: dict[str, Any] | None) -> None:
    if photos is None:
        print("\nphotos: none found")
        return
    print("\nreal photos (error against labels.json):")
    for name, p in photos.items():
        if name == "all":
            continue
        if not p["found"]:
            print(f"  {name:28s} NOT FOUND: {p['why']}")
            continue
        print(
            f"  {name:28s} max {p['max_error_px']:.3f} px  {p['error_px']}  "
            f"full {p['detect_full_frame']['median_ms']:.2f}  ROI {p['detect_roi']['median_ms']:.2f}  "
            f"refit {p['detect_refit']['median_ms']:.2f} ms"
        )
    a = photos["all"]
    print(
        f"  all photos: full frame median {a['detect_full_frame']['median_ms']:.2f} ms "
        f"p99 {a['detect_full_frame']['p99_ms']:.2f} ms;  ROI median {a['detect_roi']['median_ms']:.2f} ms "
        f"p99 {a['detect_roi']['p99_ms']:.2f} ms;  refit median {a['detect_refit']['median_ms']:.2f} ms "
        f"p99 {a['detect_refit']['p99_ms']:.2f} ms"
    )


SECTIONS = ("rendered", "bias", "tracking", "photos", "damaged", "degraded")
_PRINTERS: dict[str, Any] = {
    "rendered": _print_rendered,
    "bias": _print_bias,
    "tracking": _print_tracking,
    "photos": _print_photos,
    "damaged": _print_damaged,
    "degraded": _print_degraded,
}


def _print_report(res: dict[str, Any]) -> None:
    print(
        f"qpservo {res['environment']['qpservo']} ({res['environment']['commit']}), OpenCV {cv2.__version__}, "
        f"{res['environment']['machine']['cpus']} CPUs, cv2 threads {res['cv2_threads']}"
    )
    for section in SECTIONS:
        if section in res:
            _PRINTERS[section](res[section])


def _sections(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    unknown = [n for n in names if n not in SECTIONS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(SECTIONS)}; got {text!r}")
    return names


def _positive(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.vision", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="few frames and repeats (a smoke run of a few seconds)")
    parser.add_argument("--frames", type=int, default=300, help="random rendered poses per condition (default 300)")
    parser.add_argument("--repeat", type=int, default=200, help="timed detections per photo (default 200)")
    parser.add_argument(
        "--damaged-poses", type=_positive, default=40, help="poses of the damaged-frame set (default 40: 7,680 frames)"
    )
    parser.add_argument(
        "--degraded-frames", type=_positive, default=100, help="frames per degradation (default 100, 6 conditions)"
    )
    parser.add_argument(
        "--only",
        type=_sections,
        default=SECTIONS,
        metavar="SECTIONS",
        help=f"run only these sections (comma-separated: {','.join(SECTIONS)}; default all)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random poses")
    parser.add_argument("--photos", type=Path, default=PHOTOS, help="folder with labels.json and the photos")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads before timing (default: OpenCV's)")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.repeat = min(args.frames, 30), min(args.repeat, 20)
        args.damaged_poses, args.degraded_frames = min(args.damaged_poses, 2), min(args.degraded_frames, 10)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    camera = Camera.from_fov(50.0, 1024, 768)
    res: dict[str, Any] = {
        "environment": environment(),
        "opencv": cv2.__version__,
        "cv2_threads": cv2.getNumThreads(),
        "settings": {
            "frames": args.frames,
            "repeat": args.repeat,
            "damaged_poses": args.damaged_poses,
            "degraded_frames": args.degraded_frames,
            "seed": args.seed,
            "quick": args.quick,
            "sections": list(args.only),
        },
    }
    run = {
        "bias": lambda: bias_table(camera),
        "rendered": lambda: bench_rendered(camera, args.frames, args.seed),
        "tracking": lambda: bench_tracking(camera, max(args.frames // 2, 20)),
        "photos": lambda: bench_photos(args.photos, args.repeat),
        "damaged": lambda: bench_damaged(camera, args.damaged_poses, args.seed),
        "degraded": lambda: bench_degraded(camera, args.degraded_frames, args.seed),
    }
    for section in SECTIONS:
        if section in args.only:
            res[section] = run[section]()
    _print_report(res)
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2))
        print(f"\nwrote {args.json}")
    return res


if __name__ == "__main__":
    main()
