"""Speed and accuracy of the vision pipeline: rendering, Marker1 detection, tracking.

    python -m benchmarks.vision [--quick] [--frames 300] [--repeat 200] [--json PATH]

* Rendering: ``render_view`` time over random poses.
* Detection, full frame: ``detect_marker1`` time on rendered frames and on the real photos (median,
  p99), and on the photos with a ``MarkerTracker`` searching near the last detection (ROI).
* Tracking a moving marker: ``MarkerTracker.update`` time per frame along a rendered sweep.
* Accuracy on rendered frames (distance 0.3-1.0 m, tilt up to 40°, any spin about the view axis,
  clean and with blur/noise): detected centres against the exact image-ellipse centres, against the
  projections of the 3-D centres (the difference is the perspective bias, reported too), and
  against the projections once ``estimate_marker_pose`` has removed the bias.
* Accuracy on the real photos against their hand-checked labels.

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
    MarkerTracker,
    detect_marker1,
    estimate_marker_pose,
    marker1_plate_corners,
    perspective_bias,
    projected_circle_centres,
    projected_ellipse_centres,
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


def _print_report(res: dict[str, Any]) -> None:
    print(
        f"qpservo {res['environment']['qpservo']} ({res['environment']['commit']}), OpenCV {cv2.__version__}, "
        f"{res['environment']['machine']['cpus']} CPUs, cv2 threads {res['cv2_threads']}"
    )
    for label, r in res["rendered"].items():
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
    print("\nperspective bias of the worst circle [px], plate centred, tilted about the camera x axis:")
    print("  distance " + "".join(f"  tilt {t:>4g}°" for t in (0.0, *BIAS_TILTS_DEG)))
    for d, row in res["bias_table"].items():
        print(f"  {d:>6s} m " + "".join(f"  {v:9.3f}" for v in row.values()))
    t = res["tracking"]
    print(
        f"\ntracking a moving marker: {t['frames']} frames: {t['refits']} refitted near the prediction, "
        f"{t['roi_hits']} found in the search region, {t['full_searches']} full searches"
    )
    print(
        f"  update median {t['update']['median_ms']:.2f} ms   p99 {t['update']['p99_ms']:.2f} ms;"
        f"  error max {t['error_vs_ellipse_centre']['max_px']:.3f} px"
    )
    photos = res["photos"]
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


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.vision", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="few frames and repeats (a smoke run of a few seconds)")
    parser.add_argument("--frames", type=int, default=300, help="random rendered poses per condition (default 300)")
    parser.add_argument("--repeat", type=int, default=200, help="timed detections per photo (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random poses")
    parser.add_argument("--photos", type=Path, default=PHOTOS, help="folder with labels.json and the photos")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads before timing (default: OpenCV's)")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.repeat = min(args.frames, 30), min(args.repeat, 20)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    camera = Camera.from_fov(50.0, 1024, 768)
    res: dict[str, Any] = {
        "environment": environment(),
        "opencv": cv2.__version__,
        "cv2_threads": cv2.getNumThreads(),
        "settings": {"frames": args.frames, "repeat": args.repeat, "seed": args.seed, "quick": args.quick},
        "bias_table": bias_table(camera),
        "rendered": bench_rendered(camera, args.frames, args.seed),
        "tracking": bench_tracking(camera, max(args.frames // 2, 20)),
        "photos": bench_photos(args.photos, args.repeat),
    }
    _print_report(res)
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2))
        print(f"\nwrote {args.json}")
    return res


if __name__ == "__main__":
    main()
