"""The damaged-frame campaign of the Marker1 detector.

Frames are rendered at random poses (`benchmarks.vision.random_pose`: 0.3-1.0 m, tilts up to 40°,
σ = 1 grey level of sensor noise), then damaged:

- occlusion of one circle (`OCCLUSION_COLOURS`, `OCCLUSION_FRACTIONS`) by a grey, white,
  plate-coloured or black disc covering 2-30 % of its area
  (two thirds of them bites from the edge, one third spots inside it: glare);
- Gaussian blur, JPEG compression (quality 5-20, ``cv2.imencode``/``imdecode``), exposure ×0.2-×5;
- a second marker in the frame, red distractor discs, the marker half out of the frame.

Each frame goes to `qpservo.vision.detect_marker1` (full frame) and to a `qpservo.vision.MarkerTracker`
that saw the clean frame first (its refit and search-region paths). A detection is *correct* when
every centre is within `CORRECT_PX` of the truth (`qpservo.vision.projected_ellipse_centres`),
*not found* when it raises `qpservo.errors.MarkerNotFound`, and *silently wrong* otherwise; with a
second marker, a detection of the other one is counted apart (*other marker*).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from benchmarks.common import pa10_models
from benchmarks.vision import EYE, random_pose
from qpservo.errors import MarkerNotFound
from qpservo.vision import (
    MarkerTracker,
    detect_marker1,
    marker1_geometry,
    marker1_plate_corners,
    projected_ellipse_centres,
    render_view,
)

__all__ = ["CORRECT_PX", "OCCLUSION_COLOURS", "run_vision"]

#: A detection within this distance of the truth [px], for every centre, is correct.
CORRECT_PX = 1.5
#: Occluder colours (BGR); ``None``: the plate's own colour, sampled from the frame.
OCCLUSION_COLOURS: dict[str, tuple[int, int, int] | None] = {
    "grey": (128, 128, 128),
    "white": (255, 255, 255),
    "plate": None,
    "black": (0, 0, 0),
}
OCCLUSION_FRACTIONS = (0.02, 0.05, 0.10, 0.15, 0.20, 0.30)


@dataclass
class Frame:
    """A rendered frame and what is known of it."""

    image: np.ndarray
    pose: np.ndarray
    truth: np.ndarray
    circles: list[np.ndarray]
    plate: np.ndarray


def _circle_outlines(camera: Any, T: np.ndarray, samples: int = 96) -> list[np.ndarray]:
    geo = marker1_geometry()
    t = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    ring = np.column_stack((np.cos(t), np.sin(t), np.zeros_like(t))) * geo.radius
    out = []
    for c in geo.centres:
        pts = (c + ring) @ T[:3, :3].T + T[:3, 3]
        out.append(camera.project(pts)[0])
    return out


def _plate_outline(camera: Any, T: np.ndarray) -> np.ndarray:
    corners = marker1_plate_corners() @ T[:3, :3].T + T[:3, 3]
    return camera.project(corners)[0]


def _render(camera: Any, T: np.ndarray, rng: np.random.Generator, background: Any = (128, 128, 128)) -> np.ndarray:
    return render_view(camera, EYE, T, background=background, noise_std=1.0, rng=rng)


def _frame(camera: Any, rng: np.random.Generator, T: np.ndarray | None = None) -> Frame:
    T = random_pose(camera, rng) if T is None else T
    return Frame(
        _render(camera, T, rng),
        T,
        projected_ellipse_centres(camera, EYE, T),
        _circle_outlines(camera, T),
        _plate_outline(camera, T),
    )


def _mask(shape: tuple[int, int], polygon: np.ndarray) -> np.ndarray:
    m = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(m, [np.round(polygon * 16.0).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def _disc(shape: tuple[int, int], centre: np.ndarray, radius: float) -> np.ndarray:
    m = np.zeros(shape, dtype=np.uint8)
    cv2.circle(m, (round(centre[0] * 16), round(centre[1] * 16)), round(radius * 16), 1, -1, cv2.LINE_8, 4)
    return m.astype(bool)


def _occlude(
    frame: Frame, rng: np.random.Generator, colour: tuple[int, int, int] | None, fraction: float
) -> tuple[np.ndarray, str]:
    """Cover ``fraction`` of one circle's area with a disc of ``colour`` (a bite or an inner spot)."""
    img = frame.image.copy()
    H, W = img.shape[:2]
    k = int(rng.integers(4))
    poly = frame.circles[k]
    lo = np.maximum(np.floor(poly.min(axis=0)).astype(int) - 80, 0)
    hi = np.minimum(np.ceil(poly.max(axis=0)).astype(int) + 80, [W - 1, H - 1])
    shape = (int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1))
    local = poly - lo
    circle = _mask(shape, local)
    others = np.zeros(shape, dtype=bool)
    for j, p in enumerate(frame.circles):
        if j != k:
            others |= _mask(shape, p - lo)
    area = float(circle.sum())
    if area < 20.0:
        return img, "circle too small"
    centre = local.mean(axis=0)
    r = math.sqrt(area / math.pi)
    inside = rng.random() < 1.0 / 3.0
    best = None
    for _ in range(12):
        theta = rng.uniform(0.0, 2.0 * math.pi)
        u = np.array([math.cos(theta), math.sin(theta)])
        if inside:
            rho = r * math.sqrt(fraction) * 1.02
            d = rng.uniform(0.0, max(r - rho - 1.5, 0.0))
            disc = _disc(shape, centre + d * u, rho)
        else:
            rho = r * rng.uniform(0.45, 0.9)
            if fraction > 0.2:
                rho = max(rho, r * 0.8)
            a, b = max(r - rho, 0.0), r + rho  # overlap falls from (nearly) all to nothing as d goes a → b
            for _ in range(22):
                d = 0.5 * (a + b)
                disc = _disc(shape, centre + d * u, rho)
                got = float((disc & circle).sum()) / area
                if got > fraction:
                    a = d
                else:
                    b = d
            disc = _disc(shape, centre + b * u, rho)
        got = float((disc & circle).sum()) / area
        if (disc & others).any():
            continue
        if best is None or abs(got - fraction) < abs(best[1] - fraction):
            best = (disc, got)
        if abs(got - fraction) <= 0.2 * fraction + 0.002:
            break
    if best is None:
        return img, "no room for the occluder"
    disc, got = best
    if colour is None:
        plate = _mask(shape, frame.plate - lo) & ~circle & ~others
        region = img[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
        colour = tuple(int(v) for v in np.median(region[plate], axis=0)) if plate.any() else (0, 255, 0)
    region = img[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
    region[disc] = colour
    return img, f"{'spot' if inside else 'bite'} {got:.0%}"


def _blur(frame: Frame, sigma: float) -> np.ndarray:
    return cv2.GaussianBlur(frame.image, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)


def _jpeg(frame: Frame, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", frame.image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 BGR frame
        raise RuntimeError("cv2.imencode failed")
    return np.asarray(cv2.imdecode(buf, cv2.IMREAD_COLOR))


def _exposure(frame: Frame, gain: float) -> np.ndarray:
    return np.clip(frame.image.astype(np.float32) * gain, 0.0, 255.0).astype(np.uint8)


def _second_marker(camera: Any, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """The frame with a second plate that does not overlap the first (None if none fits)."""
    box = (frame.plate.min(axis=0), frame.plate.max(axis=0))
    for _ in range(40):
        T2 = random_pose(camera, rng, distance=(0.6, 1.2))
        p2 = _plate_outline(camera, T2)
        lo2, hi2 = p2.min(axis=0), p2.max(axis=0)
        if (lo2 > box[1] + 8).any() or (hi2 < box[0] - 8).any():
            img = render_view(camera, EYE, T2, background=frame.image)
            return img, projected_ellipse_centres(camera, EYE, T2)
    return frame.image.copy(), None


def _red_distractors(frame: Frame, rng: np.random.Generator) -> np.ndarray:
    """1-6 red discs (4-40 px) off the circles: on the background, some on the plate's green border."""
    img = frame.image.copy()
    H, W = img.shape[:2]
    keep_out = np.zeros((H, W), dtype=np.uint8)
    for poly in frame.circles:
        cv2.fillPoly(keep_out, [np.round(poly).astype(np.int32)], 1)
    keep_out = cv2.dilate(keep_out, np.ones((9, 9), np.uint8))
    for _ in range(int(rng.integers(1, 7))):
        for _ in range(30):
            rad = float(rng.uniform(4.0, 40.0))
            c = rng.uniform([rad, rad], [W - rad, H - rad])
            disc = _disc((H, W), c, rad + 2.0)
            if not (disc & keep_out.astype(bool)).any():
                shade = (int(rng.integers(0, 40)), int(rng.integers(0, 40)), int(rng.integers(200, 256)))
                cv2.circle(img, (int(c[0]), int(c[1])), int(rad), shade, -1, cv2.LINE_AA)
                break
    return img


def _half_out(camera: Any, rng: np.random.Generator) -> tuple[Frame, Frame]:
    """A frame whose marker is cut by an image border (about half of the plate outside), and the frame
    of the pose it was moved from (the whole marker in view: the tracker sees it first)."""
    T0 = random_pose(camera, rng, distance=(0.4, 0.8))
    T = T0.copy()
    d = T[2, 3]
    plate = _plate_outline(camera, T)
    centre = plate.mean(axis=0)
    side = int(rng.integers(4))
    W, H = camera.width, camera.height
    target = {0: (0.0, centre[1]), 1: (W - 1.0, centre[1]), 2: (centre[0], 0.0), 3: (centre[0], H - 1.0)}[side]
    shift = (np.array(target) - centre) + rng.uniform(-0.15, 0.15, 2) * (plate.max(axis=0) - plate.min(axis=0))
    T[0, 3] += shift[0] * d / camera.fx
    T[1, 3] += shift[1] * d / camera.fy
    return _frame(camera, rng, T), _frame(camera, rng, T0)


@dataclass
class Cell:
    """Counts for one damage and level."""

    family: str
    level: str
    frames: int = 0
    full: Counter[str] = field(default_factory=Counter)
    tracker: Counter[str] = field(default_factory=Counter)
    tracker_paths: Counter[str] = field(default_factory=Counter)
    worst_wrong_px: float = 0.0
    wrong_examples: list[str] = field(default_factory=list)
    errors_px: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts."""
        e = np.array(self.errors_px) if self.errors_px else np.zeros(0)
        return {
            "family": self.family,
            "level": self.level,
            "frames": self.frames,
            "full": dict(self.full),
            "tracker": dict(self.tracker),
            "tracker_paths": dict(self.tracker_paths),
            "worst_wrong_px": self.worst_wrong_px,
            "wrong_examples": self.wrong_examples[:5],
            "correct_error_p99_px": float(np.percentile(e, 99)) if e.size else math.nan,
        }


def _classify(det: Any, truth: np.ndarray, other: np.ndarray | None) -> tuple[str, float]:
    err = float(np.hypot(*(np.asarray(det.centres) - truth).T).max())
    if err <= CORRECT_PX:
        return "correct", err
    if other is not None and float(np.hypot(*(np.asarray(det.centres) - other).T).max()) <= CORRECT_PX:
        return "other marker", err
    return "wrong", err


def _run_detector(fn: Callable[[], Any], truth: np.ndarray, other: np.ndarray | None) -> tuple[str, float, str]:
    try:
        det = fn()
    except MarkerNotFound:
        return "not found", math.nan, ""
    except Exception as exc:  # an untyped error from the detector on a valid image is a defect
        return "raised", math.nan, f"{type(exc).__name__}: {exc}"[:200]
    what, err = _classify(det, truth, other)
    return what, err, ""


def run_vision(
    frames_per_cell: int, *, seed: int, keep_examples: bool = True, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Detect on every damage, ``frames_per_cell`` frames each (twice that for occlusions).

    Returns
    -------
    dict
        ``cells``: per damage and level, the counts of the full-frame detector and of the tracker;
        ``totals``; ``examples``: one damaged crop per family (for the figure), if ``keep_examples``.
    """
    _, camera = pa10_models()
    rng = np.random.default_rng([seed, 2024])
    cells: list[Cell] = []
    examples: dict[str, tuple[np.ndarray, str]] = {}
    t0 = time.perf_counter()

    def record(
        cell: Cell,
        frame: Frame,
        damaged: np.ndarray,
        other: np.ndarray | None,
        note: str,
        first: np.ndarray | None = None,
    ) -> None:
        cell.frames += 1
        what, err, why = _run_detector(lambda: detect_marker1(damaged), frame.truth, other)
        cell.full[what] += 1
        if what == "correct":
            cell.errors_px.append(err)
        if what == "wrong":
            cell.worst_wrong_px = max(cell.worst_wrong_px, err)
            cell.wrong_examples.append(f"full frame: {err:.2f} px ({note})")
        if what == "raised":
            cell.wrong_examples.append(f"full frame raised {why}")
        tracker = MarkerTracker()
        try:
            tracker.update(frame.image if first is None else first)
        except MarkerNotFound:
            cell.tracker["clean frame not found"] += 1
        else:
            before = (tracker.refits, tracker.roi_hits, tracker.full_searches)
            what_t, err_t, why_t = _run_detector(lambda: tracker.update(damaged), frame.truth, other)
            cell.tracker[what_t] += 1
            after = (tracker.refits, tracker.roi_hits, tracker.full_searches)
            for name, a, b in zip(("refit", "search region", "full frame"), before, after, strict=True):
                if b > a:
                    cell.tracker_paths[name] += 1
            if what_t == "wrong":
                cell.worst_wrong_px = max(cell.worst_wrong_px, err_t)
                cell.wrong_examples.append(f"tracker: {err_t:.2f} px ({note})")
            if what_t == "raised":
                cell.wrong_examples.append(f"tracker raised {why_t}")
        if keep_examples and cell.family not in examples:
            examples[cell.family] = (_crop(damaged, frame.plate), f"{cell.family} {cell.level}: {what}")

    for name, colour in OCCLUSION_COLOURS.items():
        if progress is not None:
            progress(f"occlusion {name}")
        for fraction in OCCLUSION_FRACTIONS:
            cell = Cell(f"occlusion, {name}", f"{fraction:.0%}")
            for _ in range(2 * frames_per_cell):
                frame = _frame(camera, rng)
                damaged, note = _occlude(frame, rng, colour, fraction)
                record(cell, frame, damaged, None, note)
            cells.append(cell)
    if progress is not None:
        progress("blur, JPEG, exposure, distractors")
    simple: list[tuple[str, str, Callable[[Frame], np.ndarray]]] = [("clean", "-", lambda f: f.image)]
    simple += [("blur", f"σ = {s:g} px", lambda f, s=s: _blur(f, s)) for s in (1.0, 2.0, 3.0, 5.0, 8.0)]
    simple += [("JPEG", f"quality {q}", lambda f, q=q: _jpeg(f, q)) for q in (5, 10, 15, 20)]
    simple += [("exposure", f"×{g:g}", lambda f, g=g: _exposure(f, g)) for g in (0.2, 0.35, 0.5, 2.0, 3.0, 5.0)]
    simple += [("red distractors", "1-6 discs", lambda f: _red_distractors(f, rng))]
    for family, level, damage in simple:
        cell = Cell(family, level)
        for _ in range(frames_per_cell):
            frame = _frame(camera, rng)
            record(cell, frame, damage(frame), None, level)
        cells.append(cell)
    cell = Cell("second marker", "both in view")
    for _ in range(frames_per_cell):
        frame = _frame(camera, rng)
        damaged, other = _second_marker(camera, frame, rng)
        record(cell, frame, damaged, other, "second marker")
    cells.append(cell)
    cell = Cell("half out of frame", "cut by a border")
    for _ in range(frames_per_cell):
        frame, before = _half_out(camera, rng)
        record(cell, frame, frame.image, None, "half out", first=before.image)
    cells.append(cell)
    totals: dict[str, Counter[str]] = {"full": Counter(), "tracker": Counter()}
    for c in cells:
        if c.family == "clean":
            continue
        totals["full"].update(c.full)
        totals["tracker"].update(c.tracker)
    return {
        "cells": [c.summary() for c in cells],
        "totals": {k: dict(v) for k, v in totals.items()},
        "frames": sum(c.frames for c in cells),
        "elapsed_s": time.perf_counter() - t0,
        "examples": examples if keep_examples else {},
        "correct_px": CORRECT_PX,
    }


def _crop(img: np.ndarray, plate: np.ndarray, size: int = 200) -> np.ndarray:
    """The plate's neighbourhood, scaled to ``size`` px (for the example figure)."""
    H, W = img.shape[:2]
    lo = np.clip(np.floor(plate.min(axis=0)).astype(int) - 10, 0, [W - 1, H - 1])
    hi = np.clip(np.ceil(plate.max(axis=0)).astype(int) + 10, 1, [W, H])
    if (hi - lo).min() < 4:
        lo, hi = np.array([0, 0]), np.array([W, H])
    crop = img[lo[1] : hi[1], lo[0] : hi[0]]
    scale = size / max(crop.shape[:2])
    return np.asarray(cv2.resize(crop, (max(int(crop.shape[1] * scale), 1), max(int(crop.shape[0] * scale), 1))))
