"""Find the four circles of Marker1 in a colour image.

Method
------
1. **Coarse search** on a copy shrunk 4× (area averaging), in HSV.  Pixels are
   classed as plate green, circle red or circle blue by hue windows with wide
   margins around the colours seen both in the rendered texture and in real
   photos of the print (OpenCV hue units, 0-180):

   ========  =============  ================  ========================
   class     hue window     seen (photos)     seen (texture)
   ========  =============  ================  ========================
   green     35-95          50-77             60
   red       ≤ 15 or ≥ 165  3-7               0
   blue      100-140        110-120           120
   ========  =============  ================  ========================

   with saturation ≥ 40 / 100 / 60 and value ≥ 30 / 40 / 15 (photos: plate
   S ≥ 63, V ≥ 74; red S ≥ 178; blue S ≥ 102, V ≥ 34).
2. **Plate check**: a circle candidate is a *hole* of a green region, i.e. a
   4-connected non-green component that does not touch the border and is
   enclosed by one 8-connected green region.  This is what rejects red or blue
   objects off the plate (an orange spoon has the same hue as the red circle).
   Holes are coloured by the majority of their red / blue pixels; holes much
   smaller than the largest one (< 15 % of its area) are ignored as specks.
   Exactly one red and three blue holes must lie on one green region (or, if
   no region has them, on all green regions together, e.g. a plate cut in two
   by a cable).
3. **Sub-pixel refinement** at full resolution, in a window around each hole:
   the green channel (high on the plate, low on both circle colours) is
   thresholded half-way between the two class means of an Otsu split, the
   contour around the hole's centre is traced and an ellipse is fitted to it
   (``cv2.fitEllipse``).  The centre of that ellipse is reported.
4. **Consistency checks**: every contour fits its ellipse (RMS distance and
   area ratio), the four radii agree within a factor 2, the four centres form
   a convex quadrilateral whose sides are 2-4.5 radii long (3.0 on the print),
   and the order is unambiguous: the blue circle diagonal to the red one is
   the one whose line from the red circle separates the other two.

Order: red, then clockwise in the image (u right, v down): for the printed
face this is printed top-left, top-right, bottom-right, bottom-left.

The reported centres are ellipse centres; under perspective they differ from
the projections of the circles' 3-D centres by the perspective bias (see
:func:`qpservo.vision.perspective_bias`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray
from ..errors import MarkerNotFound, ShapeError

__all__ = ["Detection", "MarkerTracker", "detect_marker1"]

log = logging.getLogger(__name__)

# HSV windows (OpenCV 8-bit units: H 0..180, S and V 0..255); see the module docstring.
_GREEN_LO = (35, 40, 30)
_GREEN_HI = (95, 255, 255)
_RED_LO1, _RED_HI1 = (0, 100, 40), (15, 255, 255)
_RED_LO2, _RED_HI2 = (165, 100, 40), (180, 255, 255)
_BLUE_LO, _BLUE_HI = (100, 60, 15), (140, 255, 255)

_SPECK_FRACTION = 0.15  # holes smaller than this fraction of the largest coloured hole are ignored
_COLOUR_MIN_FRACTION = 0.25  # at least this fraction of a hole must carry its colour
_COLOUR_DOMINANCE = 4.0  # ... and this many times more pixels than the other circle colour
_MAX_RADIUS_RATIO = 2.0  # largest / smallest circle radius
_SIDE_RADIUS_RANGE = (2.0, 4.5)  # side of the centre quadrilateral / mean radius (print: 2.97)
_MIN_SEPARATION = 0.15  # distance of a corner from the opposite diagonal / diagonal length
_MAX_FIT_RMS = (0.6, 0.04)  # contour-to-ellipse RMS ≤ max(0.6 px, 0.04 · radius)
_FILL_RANGE = (0.93, 1.07)  # contour area / ellipse area


@dataclass(frozen=True)
class Detection:
    """The four circle centres of Marker1 found in an image.

    Attributes
    ----------
    centres
        ``(4, 2)`` ellipse centres ``(u, v)`` [px], red first then clockwise in
        the image.
    axes
        ``(4, 2)`` semi-axes of the fitted ellipses, major then minor [px].
    angles
        ``(4,)`` direction of each major axis [rad], from +u towards +v.
    fit_rms
        ``(4,)`` RMS distance of the traced edge points from the fitted
        ellipse [px] (about 0.2-0.35 px for a clean edge; it includes the
        ±0.5 px quantisation of a pixel contour).
    fill_ratio
        ``(4,)`` area of the traced contour over the area of its ellipse (1 for
        a clean ellipse; an occluded circle is below).
    elapsed
        Wall-clock time of the detection [s].
    roi
        ``(x, y, width, height)`` [px] of the region that was searched.
    """

    centres: FloatArray
    axes: FloatArray
    angles: FloatArray
    fit_rms: FloatArray
    fill_ratio: FloatArray
    elapsed: float
    roi: tuple[int, int, int, int]

    @property
    def radii(self) -> FloatArray:
        """``(4,)`` geometric-mean radii ``sqrt(a·b)`` of the ellipses [px]."""
        return np.sqrt(self.axes[:, 0] * self.axes[:, 1])

    @property
    def quality(self) -> float:
        """Worst ellipse-fit RMS of the four circles [px]; smaller is better."""
        return float(self.fit_rms.max())

    def bounding_box(self) -> tuple[float, float, float, float]:
        """``(u_min, v_min, u_max, v_max)`` [px] around the four ellipses."""
        r = self.axes[:, 0]
        lo = (self.centres - r[:, None]).min(axis=0)
        hi = (self.centres + r[:, None]).max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _check_image(image: object) -> NDArray[np.uint8]:
    if not isinstance(image, np.ndarray):
        raise ShapeError(f"image: expected a numpy array of shape (H, W, 3), uint8 BGR; got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        hint = " (the marker is found by colour; a grey image will not do)" if image.ndim == 2 else ""
        raise ShapeError(f"image: expected shape (H, W, 3), uint8 BGR; got shape {image.shape}{hint}")
    if image.dtype != np.uint8:
        raise ShapeError(f"image: expected dtype uint8 (BGR, 0-255); got {image.dtype}")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise ShapeError(f"image: expected at least 16 × 16 px; got {image.shape[1]} × {image.shape[0]}")
    if image.strides[2] != 1 or image.strides[1] != 3 or image.strides[0] <= 0:
        image = np.ascontiguousarray(image)
    return image


def _check_roi(roi: Sequence[float], width: int, height: int) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (float(v) for v in roi)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"roi: expected (x, y, width, height) [px], got {roi!r}") from exc
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise ShapeError(f"roi: expected finite (x, y, width, height) with width, height > 0 [px], got {roi!r}")
    x0 = max((math.floor(x)), 0)
    y0 = max((math.floor(y)), 0)
    x1 = min((math.ceil(x + w)), width)
    y1 = min((math.ceil(y + h)), height)
    if x1 - x0 < 16 or y1 - y0 < 16:
        raise MarkerNotFound(f"roi {roi!r} leaves less than 16 × 16 px inside the {width} × {height} image")
    return x0, y0, x1 - x0, y1 - y0


def _shrink(img: NDArray[np.uint8], factor: int) -> NDArray[np.uint8]:
    """Area-average by ``factor`` (1, 2 or 4); ``img``'s sides are multiples of ``factor``."""
    out = img
    while factor > 1:
        h, w = out.shape[:2]
        out = cv2.resize(out, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        factor //= 2
    return out


@dataclass
class _Hole:
    label: int
    x: int
    y: int
    w: int
    h: int
    area: int
    centroid: tuple[float, float]
    colour: str  # "red", "blue" or "other"
    plate: int


@dataclass
class _Circle:
    centre: NDArray[np.float64]
    axes: tuple[float, float]
    angle: float
    rms: float
    fill: float
    hole: _Hole = field(repr=False)


def _holes(small: NDArray[np.uint8], min_area: float) -> tuple[list[_Hole], int]:
    """Red, blue and other holes of the green regions in the shrunk image; also the number of green pixels.

    A hole is an 8-connected non-green component that does not touch the border; it is therefore
    enclosed by a 4-connected green ring, whose region (4-connected) is the hole's plate.
    """
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    green = cv2.inRange(hsv, _GREEN_LO, _GREEN_HI)
    n_green = int(cv2.countNonZero(green))
    if n_green < 4 * min_area:
        return [], n_green
    _, lab, stats, cents = cv2.connectedComponentsWithStats(cv2.bitwise_not(green), connectivity=8)
    H, W = green.shape
    x, y, w, h, a = (stats[:, i] for i in range(5))
    inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H) & (a >= min_area)
    inner[0] = False
    idx = np.flatnonzero(inner)
    if idx.size == 0:
        return [], n_green
    _, glab = cv2.connectedComponents(green, connectivity=4)
    holes = []
    for i in idx:
        xi, yi, wi, hi, ai = (int(v) for v in stats[i])
        sl = (slice(yi, yi + hi), slice(xi, xi + wi))
        mine = lab[sl] == i
        box = hsv[sl]
        red = cv2.bitwise_or(cv2.inRange(box, _RED_LO1, _RED_HI1), cv2.inRange(box, _RED_LO2, _RED_HI2))
        n_red = int(np.count_nonzero(red[mine]))
        n_blue = int(np.count_nonzero(cv2.inRange(box, _BLUE_LO, _BLUE_HI)[mine]))
        colour = "other"
        need = _COLOUR_MIN_FRACTION * ai
        if n_red >= need and n_red >= _COLOUR_DOMINANCE * n_blue:
            colour = "red"
        elif n_blue >= need and n_blue >= _COLOUR_DOMINANCE * n_red:
            colour = "blue"
        first = int(np.argmax(mine[0]))  # leftmost pixel of the hole in its top row
        plate = int(glab[yi, xi + first - 1])  # its left neighbour is green
        holes.append(_Hole(int(i), xi, yi, wi, hi, ai, (float(cents[i, 0]), float(cents[i, 1])), colour, plate))
    return holes, n_green


def _select(holes: list[_Hole]) -> list[_Hole]:
    """One red and three blue holes on one plate, or raise MarkerNotFound saying why."""
    coloured = [h for h in holes if h.colour != "other"]
    if not coloured:
        n_other = len(holes)
        extra = f" ({n_other} hole(s) of another colour)" if n_other else ""
        raise MarkerNotFound(f"no red or blue circle inside a green plate{extra}")
    biggest = max(h.area for h in coloured)
    coloured = [h for h in coloured if h.area >= _SPECK_FRACTION * biggest]
    plates: dict[int, list[_Hole]] = {}
    for h in coloured:
        plates.setdefault(h.plate, []).append(h)

    def counts(hs: list[_Hole]) -> tuple[int, int]:
        return sum(h.colour == "red" for h in hs), sum(h.colour == "blue" for h in hs)

    good = [hs for hs in plates.values() if counts(hs) == (1, 3)]
    if len(good) > 1:
        raise MarkerNotFound(f"ambiguous: {len(good)} green regions each hold one red and three blue circles")
    if len(good) == 1:
        return good[0]
    if len(plates) > 1 and counts(coloured) == (1, 3):
        return coloured  # a plate split into several green regions, e.g. by a thin occluder
    best = max(plates.values(), key=lambda hs: (len(hs), sum(h.area for h in hs)))
    n_red, n_blue = counts(best)
    n_other = sum(h.colour == "other" and h.plate == best[0].plate for h in holes)
    what = "too many circles" if n_red > 1 or n_blue > 3 else "not enough circles"
    extra = f", and {n_other} hole(s) of another colour (covered or occluded circle?)" if n_other else ""
    where = f" (best of {len(plates)} green regions)" if len(plates) > 1 else ""
    raise MarkerNotFound(
        f"{what}: found {n_red} red and {n_blue} blue circle(s) inside the green plate{where}{extra};"
        " expected 1 red and 3 blue"
    )


def _otsu_mid_level(win: NDArray[np.uint8]) -> tuple[float, float, float]:
    """Otsu split of a window; returns (dark mean, bright mean, their midpoint) [grey levels]."""
    _, dark_mask = cv2.threshold(win, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    n_dark = cv2.countNonZero(dark_mask)
    if n_dark == 0 or n_dark == win.size:
        m = float(cv2.mean(win)[0])
        return m, m, m
    dark = float(cv2.mean(win, mask=dark_mask)[0])
    bright = float(cv2.mean(win, mask=cv2.bitwise_not(dark_mask))[0])
    return dark, bright, 0.5 * (dark + bright)


def _refine(
    image: NDArray[np.uint8], hole: _Hole, factor: int, ox: int, oy: int, index: int, min_contrast: float
) -> _Circle:
    """Fit an ellipse to one circle's edge at full resolution."""
    H, W = image.shape[:2]
    r_est = 0.5 * factor * max(hole.w, hole.h)
    pad = math.ceil(2 + factor + 0.25 * r_est)
    X0 = ox + factor * hole.x - pad
    Y0 = oy + factor * hole.y - pad
    X1 = ox + factor * (hole.x + hole.w) + pad
    Y1 = oy + factor * (hole.y + hole.h) + pad
    cut = X0 < 0 or Y0 < 0 or X1 > W or Y1 > H
    X0, Y0, X1, Y1 = max(X0, 0), max(Y0, 0), min(X1, W), min(Y1, H)
    win = np.ascontiguousarray(image[Y0:Y1, X0:X1, 1])
    dark, bright, level = _otsu_mid_level(win)
    u, v = ox + factor * hole.centroid[0], oy + factor * hole.centroid[1]
    name = f"circle {index} ({hole.colour}, near u={u:.0f}, v={v:.0f})"
    if bright - dark < min_contrast:
        raise MarkerNotFound(f"{name}: too little contrast with the plate ({bright - dark:.0f} grey levels)")
    _, binary = cv2.threshold(win, level, 255, cv2.THRESH_BINARY_INV)  # 255 where win <= level
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    seed = (
        factor * hole.centroid[0] + (factor - 1) / 2.0 + ox - X0,
        factor * hole.centroid[1] + (factor - 1) / 2.0 + oy - Y0,
    )
    inside = [c for c in contours if cv2.pointPolygonTest(c, seed, False) >= 0]
    if not inside:
        raise MarkerNotFound(f"{name}: no closed edge around the circle at full resolution")
    contour = max(inside, key=cv2.contourArea)
    bx, by, bw, bh = cv2.boundingRect(contour)
    if bx == 0 or by == 0 or bx + bw == win.shape[1] or by + bh == win.shape[0]:
        why = "is cut by the image border" if cut else "merges with its surroundings"
        raise MarkerNotFound(f"{name} {why}")
    if len(contour) < 12:
        raise MarkerNotFound(f"{name}: too small to fit ({len(contour)} edge pixels)")
    (cx, cy), (d1, d2), ang = cv2.fitEllipse(contour)
    pts = contour.reshape(-1, 2).astype(np.float64)
    # fitEllipse: the first diameter lies along `ang` (degrees, from +u towards +v)
    th = math.radians(ang)
    c, s = math.cos(th), math.sin(th)
    a1, a2 = 0.5 * d1, 0.5 * d2
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    p = dx * c + dy * s
    q = -dx * s + dy * c
    rho = np.sqrt((p / a1) ** 2 + (q / a2) ** 2)
    dist = (rho - 1.0) * np.hypot(p, q) / np.maximum(rho, 1e-12)
    rms = float(np.sqrt(np.mean(dist * dist)))
    fill = float(cv2.contourArea(contour) / (math.pi * a1 * a2))
    if a1 >= a2:
        axes, major = (a1, a2), th
    else:
        axes, major = (a2, a1), th + 0.5 * math.pi
    major = (major + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    radius = math.sqrt(a1 * a2)
    if rms > max(_MAX_FIT_RMS[0], _MAX_FIT_RMS[1] * radius) or not _FILL_RANGE[0] <= fill <= _FILL_RANGE[1]:
        raise MarkerNotFound(
            f"{name} is not an ellipse (edge RMS {rms:.2f} px, area ratio {fill:.3f}); partly covered or merged?"
        )
    return _Circle(np.array((cx + X0, cy + Y0)), axes, major, rms, fill, hole)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _order(circles: list[_Circle]) -> list[_Circle]:
    """Red first, then clockwise in the image (v down); raise if the layout is not the marker's."""
    red = next(c for c in circles if c.hole.colour == "red")
    blues = [c for c in circles if c.hole.colour == "blue"]
    radii = np.array([math.sqrt(c.axes[0] * c.axes[1]) for c in circles])
    if radii.max() > _MAX_RADIUS_RATIO * radii.min():
        raise MarkerNotFound(f"circle radii differ too much ({radii.min():.1f} to {radii.max():.1f} px)")
    p0 = red.centre
    diagonal = []
    for j in range(3):
        d = blues[j].centre - p0
        length = float(np.hypot(*d))
        others = [blues[k] for k in range(3) if k != j]
        sides = [_cross(d, o.centre - p0) / max(length, 1e-9) for o in others]
        if sides[0] * sides[1] < 0 and min(abs(sides[0]), abs(sides[1])) >= _MIN_SEPARATION * length:
            diagonal.append(j)
    if len(diagonal) != 1:
        raise MarkerNotFound("ambiguous order: no single blue circle lies diagonally opposite the red one")
    j = diagonal[0]
    p2 = blues[j]
    a, b = (blues[k] for k in range(3) if k != j)
    d = p2.centre - p0
    p1, p3 = (a, b) if _cross(d, a.centre - p0) < 0 else (b, a)
    # the other diagonal must separate the red circle from its partner, too (convex quadrilateral)
    e = p3.centre - p1.centre
    s0, s2 = _cross(e, p0 - p1.centre), _cross(e, p2.centre - p1.centre)
    if s0 * s2 >= 0:
        raise MarkerNotFound("the four circles do not form a convex quadrilateral")
    ordered = [red, p1, p2, p3]
    pts = np.array([c.centre for c in ordered])
    side = float(np.mean(np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)))
    ratio = side / float(radii.mean())
    if not _SIDE_RADIUS_RANGE[0] <= ratio <= _SIDE_RADIUS_RANGE[1]:
        lo, hi = _SIDE_RADIUS_RANGE
        raise MarkerNotFound(f"circle spacing {side:.1f} px is {ratio:.2f} radii, expected {lo}-{hi}")
    return ordered


def detect_marker1(
    image: NDArray[np.uint8],
    *,
    roi: Sequence[float] | None = None,
    downsample: int = 4,
    min_radius: float = 10.0,
    min_contrast: float = 20.0,
) -> Detection:
    """Find the four circle centres of Marker1 with sub-pixel accuracy.

    Parameters
    ----------
    image
        ``(H, W, 3)`` uint8 BGR image (as ``cv2.imread`` gives).
    roi
        ``(x, y, width, height)`` [px]: search only this region (clipped to the
        image); the result is in whole-image pixels.  The region must contain
        some green plate around every circle.
    downsample
        Shrink factor of the coarse search: 1, 2 or 4.  Use 2 or 1 for circles
        smaller than about 12 px radius.
    min_radius
        Smallest circle radius looked for [px, full resolution].
    min_contrast
        Smallest difference of the green channel between plate and circle
        [grey levels].

    Returns
    -------
    Detection
        Centres in the order red, then clockwise in the image.

    Raises
    ------
    MarkerNotFound
        If exactly one red and three blue circles on a green plate, in the
        marker's layout, are not found; the message says why.
    ShapeError
        If ``image`` is not an ``(H, W, 3)`` uint8 array or an argument is malformed.
    """
    t0 = time.perf_counter()
    img = _check_image(image)
    if downsample not in (1, 2, 4):
        raise ShapeError(f"downsample: expected 1, 2 or 4, got {downsample!r}")
    if not (math.isfinite(min_radius) and min_radius >= 2.0):
        raise ShapeError(f"min_radius: expected a radius >= 2 px, got {min_radius!r}")
    H, W = img.shape[:2]
    x, y, w, h = (0, 0, W, H) if roi is None else _check_roi(roi, W, H)
    f = downsample
    wc, hc = (w // f) * f, (h // f) * f
    small = _shrink(img[y : y + hc, x : x + wc], f)
    min_area = 0.5 * math.pi * (min_radius / f) ** 2
    holes, n_green = _holes(small, min_area)
    if n_green < 4 * min_area:
        raise MarkerNotFound(f"no green plate: {n_green} green pixels at 1/{f} scale")
    chosen = _select(holes)
    circles = [_refine(img, hole, f, x, y, k, min_contrast) for k, hole in enumerate(chosen)]
    ordered = _order(circles)
    det = Detection(
        centres=np.array([c.centre for c in ordered]),
        axes=np.array([c.axes for c in ordered]),
        angles=np.array([c.angle for c in ordered]),
        fit_rms=np.array([c.rms for c in ordered]),
        fill_ratio=np.array([c.fill for c in ordered]),
        elapsed=time.perf_counter() - t0,
        roi=(x, y, w, h),
    )
    for arr in (det.centres, det.axes, det.angles, det.fit_rms, det.fill_ratio):
        arr.setflags(write=False)
    return det


class MarkerTracker:
    """Detect Marker1 frame after frame, searching near the last detection first.

    Parameters
    ----------
    margin
        Search-region margin around the last four ellipses, as a fraction of
        the mean distance between neighbouring centres (the plate's green
        border is about 0.34 of it, plus the motion between frames).
    downsample, min_radius, min_contrast
        Passed to :func:`detect_marker1`.  In the search region the shrink
        factor is lowered automatically when the circles get small.

    Attributes
    ----------
    last
        The last successful detection, or None.
    roi_hits, full_searches
        How many frames were found in the search region, and how many needed
        a full-frame search.
    """

    def __init__(
        self, *, margin: float = 0.75, downsample: int = 4, min_radius: float = 10.0, min_contrast: float = 20.0
    ) -> None:
        if not (math.isfinite(margin) and margin > 0.0):
            raise ShapeError(f"margin: expected a positive fraction, got {margin!r}")
        self.margin = float(margin)
        self.downsample = downsample
        self.min_radius = min_radius
        self.min_contrast = min_contrast
        self.last: Detection | None = None
        self.roi_hits = 0
        self.full_searches = 0

    def reset(self) -> None:
        """Forget the last detection: the next frame is searched in full."""
        self.last = None

    def search_region(self) -> tuple[int, int, int, int] | None:
        """``(x, y, width, height)`` [px] to search first, or None without a previous detection."""
        if self.last is None:
            return None
        u0, v0, u1, v1 = self.last.bounding_box()
        c = self.last.centres
        side = float(np.mean(np.hypot(*(np.roll(c, -1, axis=0) - c).T)))
        pad = self.margin * side + 4.0
        x0, y0 = math.floor(u0 - pad), math.floor(v0 - pad)
        return x0, y0, math.ceil(u1 + pad) - x0, math.ceil(v1 + pad) - y0

    def update(self, image: NDArray[np.uint8]) -> Detection:
        """Detect the marker in the next frame.

        Parameters
        ----------
        image
            ``(H, W, 3)`` uint8 BGR image.

        Returns
        -------
        Detection
            ``roi`` tells where it was found.

        Raises
        ------
        MarkerNotFound
            If neither the search region nor the full frame holds the marker
            (the tracker then forgets it).
        """
        roi = self.search_region()
        if roi is not None and self.last is not None:
            small = float(self.last.axes[:, 1].min())
            f = self.downsample
            while f > 1 and small / f < 4.0:
                f //= 2
            try:
                det = detect_marker1(
                    image, roi=roi, downsample=f, min_radius=self.min_radius, min_contrast=self.min_contrast
                )
            except MarkerNotFound as exc:
                log.debug("marker not in the search region %s (%s); searching the full frame", roi, exc)
            else:
                self.last = det
                self.roi_hits += 1
                return det
        self.full_searches += 1
        try:
            det = detect_marker1(
                image, downsample=self.downsample, min_radius=self.min_radius, min_contrast=self.min_contrast
            )
        except MarkerNotFound:
            self.last = None
            raise
        self.last = det
        return det
