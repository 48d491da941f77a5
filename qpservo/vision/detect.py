"""Find the four circles of Marker1 in a colour image.

Method
------
1. **Coarse search** on a copy shrunk 4× (area averaging, two 2× steps), in
   HSV.  Pixels are classed as plate green, circle red or circle blue by hue
   windows with wide margins around the colours seen both in the rendered
   texture and in the real photos of the print (OpenCV units: hue 0-180,
   saturation S and value V 0-255):

   | class | hue window     | S, V at least | seen in the photos (H; S, V)  | texture |
   |-------|----------------|---------------|-------------------------------|---------|
   | green | 35-95          | 40, 20        | 50-77; S ≥ 63, V ≥ 74         | 60      |
   | red   | ≤ 15 or ≥ 165  | 100, 30       | 3-7; S ≥ 178, V ≥ 116         | 0       |
   | blue  | 100-140        | 60, 8         | 110-120; S ≥ 102, V ≥ 34      | 120     |

   Hue alone does not tell the red circle from an orange spoon (hue 8), so:
2. **Plate check**: a circle candidate is a *hole* of a green region (the
   contours of the green mask, ``RETR_CCOMP``): a non-green region entirely
   enclosed by green.  A hole takes the colour of most of its pixels if at
   least a quarter of them have it and four times more than the other circle
   colour; holes smaller than 15 % of the largest coloured one are ignored as
   specks.  Exactly one red and three blue holes must lie in one green region
   (or, if no region has them, in all green regions together: a plate cut in
   two by a thin cable).  Otherwise `MarkerNotFound` says what was found.
3. **Sub-pixel refinement** at full resolution, in a window around each hole:
   a channel with high contrast between plate and circle (G for blue, and
   (G − R)/2 + 128 for red) is thresholded half-way between the two class
   means of an Otsu split, the contour around the hole's centre is traced,
   and the ellipse with the same area moments as that contour is taken: its
   centre is reported.  For an ellipse this equals a least-squares ellipse
   fit to the edge, and it is cheaper.
4. **Consistency checks**: every contour is an ellipse, and the four make
   one view of the marker:

   * the edge's RMS distance from its ellipse is at most 0.8 px (clean edges
     0.22-0.57 px; heavy JPEG up to 0.84 px);
   * the edge distance averaged along the contour over 0.35 radii (at least 5
     pixels) stays within 1.2 px everywhere: the ±0.5 px quantisation of a pixel
     contour averages out, the bite or bump of an occluder does not (clean
     edges ≤ 0.81 px, heavy JPEG up to 1.9 px; the covered circles the old
     checks passed ≥ 2.2 px);
   * arc coverage: at least 80 % of the ellipse's perimeter has the averaged
     edge within 0.5 px of it (clean edges ≥ 96 %, heavy JPEG ≥ 74 %; the
     covered circles the old checks passed ≤ 67 %);
   * the contour's area over that of its moment ellipse is ≥ 0.98 (1 for an
     ellipse, 0.955 for a square);
   * the plane homography through the four centres (texture circle centres to
     image ellipse centres, corrected once for the perspective bias) predicts each
     circle's image ellipse; its semi-axes must match the measured ones within
     2 px + 10 %: a foreign disc over one circle breaks it (blur, exposure
     and JPEG move the four measured edges by up to 1.9 px against it);
   * the four radii agree within a factor 2, the centres form a convex
     quadrilateral whose mean side is 2-4.5 radii (2.97 on the print), and the
     order is unambiguous: exactly one blue circle's line from the red one
     separates the other two, each by at least 15 % of that diagonal.

   The edge thresholds come from ``python -m benchmarks.vision --damaged``
   and the runs behind it (see docs/vision.md): on rendered frames with one
   circle 2-30 % covered by grey, white, plate-coloured or black patches, no
   detection is more than 1.5 px off, while clean, blurred, noisy, dark and
   bright frames are found as before.

Order: red, then clockwise in the image (u right, v down): for the printed
face this is printed top-left, top-right, bottom-right, bottom-left.

The reported centres are ellipse centres; under perspective they differ from
the projections of the circles' 3-D centres by the perspective bias (see
`qpservo.vision.perspective_bias`, and `qpservo.vision.estimate_marker_pose`
to remove it).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import FixedSettings, FloatArray, as_float_array
from ..errors import MarkerNotFound, RangeError, ShapeError
from ._checks import flag, real, whole
from .marker import marker1_geometry

__all__ = ["Detection", "MarkerTracker", "detect_marker1", "refit_marker1"]

log = logging.getLogger(__name__)

# HSV windows (OpenCV 8-bit units: H 0..180, S and V 0..255); see the module docstring.
_GREEN_LO = (35, 40, 20)
_GREEN_HI = (95, 255, 255)
_RED_LO1, _RED_HI1 = (0, 100, 30), (15, 255, 255)
_RED_LO2, _RED_HI2 = (165, 100, 30), (180, 255, 255)
_BLUE_LO, _BLUE_HI = (100, 60, 8), (140, 255, 255)

_SPECK_FRACTION = 0.15  # holes smaller than this fraction of the largest coloured hole are ignored
_COLOUR_MIN_FRACTION = 0.25  # at least this fraction of a hole must carry its colour
_COLOUR_DOMINANCE = 4.0  # ... and this many times more pixels than the other circle colour
_MAX_RADIUS_RATIO = 2.0  # largest / smallest circle radius
_SIDE_RADIUS_RANGE = (2.0, 4.5)  # side of the centre quadrilateral / mean radius (print: 2.97)
_MIN_SEPARATION = 0.15  # distance of a corner from the opposite diagonal / diagonal length
# Edge checks (see the module docstring for the figures they were set from)
_MAX_FIT_RMS = 0.8  # contour-to-ellipse RMS [px]
_FILL_RANGE = (0.98, 1.01)  # contour area / area of its moment ellipse (1 for an ellipse, 0.955 for a square)
_SMOOTHING = 0.35  # the edge deviation is averaged over this many radii of contour (at least 5 edge pixels)
_MAX_EDGE_DEVIATION = 1.2  # largest smoothed distance of the edge from its ellipse [px]
_ARC_TOL = 0.5  # an arc of the ellipse is supported where the smoothed edge lies this close to it [px]
_MIN_ARC_COVERAGE = 0.8  # fraction of the ellipse's perimeter that must be supported
# The four ellipses against the plane homography through their centres: semi-axis mismatch allowed [px]
_MAX_AXIS_MISMATCH = (2.0, 0.1)  # 2 px + 10 % of the predicted semi-axis
_EDGE_INSET = 0.45  # the traced boundary-pixel centres lie this far inside the edge [px]


@dataclass(frozen=True)
class Detection:
    """The four circle centres of Marker1 found in an image.

    Attributes
    ----------
    centres
        ``(4, 2)`` ellipse centres ``(u, v)`` [px], red first then clockwise in
        the image.
    axes
        ``(4, 2)`` semi-axes of the ellipses, major then minor [px] (to the
        50 % level of the edge, within about 0.1 px on rendered frames).
    angles
        ``(4,)`` direction of each major axis [rad] in ``[-π/2, π/2)``, from
        +u towards +v.
    fit_rms
        ``(4,)`` RMS distance of the traced edge pixels from the ellipse [px]:
        about 0.25-0.45 px for a clean edge (it includes the ±0.5 px
        quantisation of a pixel contour); above 0.8 px the circle is rejected.
    fill_ratio
        ``(4,)`` area of the traced contour over that of the ellipse with its
        second moments: 1 for an ellipse, less for any other shape (0.955 for a
        square); below 0.98 the circle is rejected.
    edge_deviation
        ``(4,)`` largest distance of the edge from the ellipse once averaged
        along the contour over 0.35 radii (at least 5 pixels) [px]: about
        0.2-0.8 px for a clean edge; above 1.2 px the circle is rejected
        (something covers or touches it).
    arc_coverage
        ``(4,)`` fraction of the ellipse's perimeter along which the averaged
        edge lies within 0.5 px of it: 1 for a clean edge; below 0.8 the
        circle is rejected.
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
    edge_deviation: FloatArray
    arc_coverage: FloatArray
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
        """The box around the four ellipses.

        Returns
        -------
        tuple of float
            ``(u_min, v_min, u_max, v_max)`` [px].
        """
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
    if isinstance(roi, (str, bytes)):
        raise ShapeError(f"roi: expected (x, y, width, height) [px], got {roi!r}")
    try:
        values = list(roi)
    except TypeError:
        raise ShapeError(f"roi: expected (x, y, width, height) [px], got {roi!r}") from None
    if len(values) != 4:
        raise ShapeError(f"roi: expected (x, y, width, height) [px], got {roi!r}")
    x, y, w, h = (real(v, "roi", units="px") for v in values)
    if w <= 0 or h <= 0:
        raise RangeError(f"roi: expected width and height > 0 px, got {roi!r}")
    x0 = max(math.floor(x), 0)
    y0 = max(math.floor(y), 0)
    x1 = min(math.ceil(x + w), width)
    y1 = min(math.ceil(y + h), height)
    if x1 - x0 < 16 or y1 - y0 < 16:
        raise MarkerNotFound(f"roi {roi!r} leaves less than 16 × 16 px inside the {width} × {height} image")
    return x0, y0, x1 - x0, y1 - y0


def _shrink(img: NDArray[np.uint8], factor: int) -> NDArray[np.uint8]:
    """Area-average by ``factor`` (1, 2 or 4); ``img``'s sides are multiples of ``factor``."""
    out = img
    while factor > 1:
        h, w = out.shape[:2]
        out = np.asarray(cv2.resize(out, (w // 2, h // 2), interpolation=cv2.INTER_AREA), dtype=np.uint8)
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
    plate: int  # index of the enclosing green region's outline
    plate_at_border: bool  # whether that green region touches the border of the searched image


@dataclass
class _Circle:
    centre: tuple[float, float]
    axes: tuple[float, float]
    angle: float
    rms: float
    fill: float
    colour: str
    deviation: float
    coverage: float


def _holes(small: NDArray[np.uint8], min_area: float) -> tuple[list[_Hole], int]:
    """Red, blue and other holes of the green regions in the shrunk image; also the number of green pixels.

    The green mask's contours (``RETR_CCOMP``) give each green region's outline and its holes: the
    non-green regions it encloses.  A hole's plate is the green region around it.
    """
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    green = cv2.inRange(hsv, _GREEN_LO, _GREEN_HI)
    n_green = int(cv2.countNonZero(green))
    if n_green < 4 * min_area:
        return [], n_green
    contours, hierarchy = cv2.findContours(green, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return [], n_green
    holes = []
    H, W = green.shape
    at_border: dict[int, bool] = {}
    for i in np.flatnonzero(hierarchy[0, :, 3] >= 0):
        contour = contours[int(i)]
        if cv2.contourArea(contour) < min_area:
            continue
        xi, yi, wi, hi = cv2.boundingRect(contour)
        box = hsv[yi : yi + hi, xi : xi + wi]
        inside = np.zeros((hi, wi), dtype=np.uint8)
        cv2.drawContours(inside, [contour], 0, 255, thickness=cv2.FILLED, offset=(-xi, -yi))
        cv2.bitwise_and(inside, cv2.bitwise_not(green[yi : yi + hi, xi : xi + wi]), dst=inside)
        m = cv2.moments(inside, binaryImage=True)
        area = m["m00"]
        if area < min_area:
            continue
        red = cv2.bitwise_or(cv2.inRange(box, _RED_LO1, _RED_HI1), cv2.inRange(box, _RED_LO2, _RED_HI2))
        n_red = cv2.countNonZero(cv2.bitwise_and(red, inside))
        n_blue = cv2.countNonZero(cv2.bitwise_and(cv2.inRange(box, _BLUE_LO, _BLUE_HI), inside))
        colour = "other"
        need = _COLOUR_MIN_FRACTION * area
        if n_red >= need and n_red >= _COLOUR_DOMINANCE * n_blue:
            colour = "red"
        elif n_blue >= need and n_blue >= _COLOUR_DOMINANCE * n_red:
            colour = "blue"
        centroid = (xi + m["m10"] / area, yi + m["m01"] / area)
        plate = int(hierarchy[0, i, 3])
        if plate not in at_border:
            px, py, pw, ph = cv2.boundingRect(contours[plate])
            at_border[plate] = px == 0 or py == 0 or px + pw == W or py + ph == H
        holes.append(_Hole(int(i), xi, yi, wi, hi, int(area), centroid, colour, plate, at_border[plate]))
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
    border = ""
    if what == "not enough circles" and best[0].plate_at_border:
        border = "; the plate runs off the searched image, and circles cut by its border are not counted"
    if (n_red, n_blue) == (3, 1):
        border += "; red and blue swapped: an RGB image? detect_marker1 expects BGR, as cv2.imread gives"
    raise MarkerNotFound(
        f"{what}: found {n_red} red and {n_blue} blue circle(s) inside the green plate{where}{extra};"
        f" expected 1 red and 3 blue{border}"
    )


def _colour_name(bgr: Sequence[float]) -> str:
    """Class of one mean colour by the HSV windows: "red", "blue", "green" or "other"."""
    px = np.clip(np.rint(np.asarray(bgr, dtype=np.float64)), 0, 255).astype(np.uint8).reshape(1, 1, 3)
    hsv = cv2.cvtColor(px, cv2.COLOR_BGR2HSV)
    for name, lo, hi in (
        ("red", _RED_LO1, _RED_HI1),
        ("red", _RED_LO2, _RED_HI2),
        ("blue", _BLUE_LO, _BLUE_HI),
        ("green", _GREEN_LO, _GREEN_HI),
    ):
        if cv2.inRange(hsv, lo, hi)[0, 0]:
            return name
    return "other"


def _traced(
    win: NDArray[np.uint8], level: float, local: tuple[float, float]
) -> tuple[NDArray[np.int32] | None, NDArray[np.uint8]]:
    """The closed dark contour around ``local`` at ``level`` (None if there is none, or it touches
    the window's edge: it merged with what lies beyond the circle), and the thresholded window."""
    binary = np.asarray(cv2.threshold(win, level, 255, cv2.THRESH_BINARY_INV)[1], dtype=np.uint8)  # 255: win <= level
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    inside = [c for c in contours if cv2.pointPolygonTest(c, local, False) >= 0]
    if not inside:
        return None, binary
    contour = inside[0] if len(inside) == 1 else max(inside, key=cv2.contourArea)
    bx, by, bw, bh = cv2.boundingRect(contour)
    if bx == 0 or by == 0 or bx + bw == win.shape[1] or by + bh == win.shape[0]:
        return None, binary
    return np.asarray(contour, dtype=np.int32), binary


@functools.lru_cache(maxsize=256)
def _inscribed(h: int, w: int) -> NDArray[np.uint8]:
    """A filled ellipse inscribed in an ``h × w`` window (255 inside), cached by size."""
    mask = np.zeros((h, w), dtype=np.uint8)
    cv2.ellipse(mask, ((0.5 * (w - 1), 0.5 * (h - 1)), (float(w), float(h)), 0.0), 255, thickness=-1)
    mask.setflags(write=False)
    return mask


def _otsu_mid_level(win: NDArray[np.uint8], *, mask: NDArray[np.uint8] | None = None) -> tuple[float, float, float]:
    """Otsu split of a window (or of its pixels under ``mask``); returns (dark mean, bright mean,
    their midpoint) [grey levels]."""
    if mask is not None:
        values = win[mask > 0].reshape(1, -1)
        if values.size == 0:
            return 0.0, 0.0, 0.0
        t, _ = cv2.threshold(values, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        low, high = values[values <= t], values[values > t]
        if low.size == 0 or high.size == 0:
            m = float(values.mean())
            return m, m, m
        dark_m, bright_m = float(low.mean()), float(high.mean())
        return dark_m, bright_m, 0.5 * (dark_m + bright_m)
    _, dark_mask = cv2.threshold(win, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    n = win.size
    n_dark = cv2.countNonZero(dark_mask)
    total = float(cv2.mean(win)[0])
    if n_dark == 0 or n_dark == n:
        return total, total, total
    dark = float(cv2.mean(win, mask=dark_mask)[0])
    bright = (total * n - dark * n_dark) / (n - n_dark)
    return dark, bright, 0.5 * (dark + bright)


def _refine(image: NDArray[np.uint8], hole: _Hole, factor: int, ox: int, oy: int, min_contrast: float) -> _Circle:
    """Fit an ellipse to the edge of the circle found as ``hole`` at 1/``factor`` scale, at full resolution."""
    r_est = 0.5 * factor * max(hole.w, hole.h)
    pad = math.ceil(2 + factor + 0.25 * r_est)
    window = (
        ox + factor * hole.x - pad,
        oy + factor * hole.y - pad,
        ox + factor * (hole.x + hole.w) + pad,
        oy + factor * (hole.y + hole.h) + pad,
    )
    seed = (
        ox + factor * hole.centroid[0] + (factor - 1) / 2.0,
        oy + factor * hole.centroid[1] + (factor - 1) / 2.0,
    )
    return _fit(image, window, seed, hole.colour, min_contrast)


@functools.lru_cache(maxsize=64)
def _bin_directions(nb: int) -> tuple[FloatArray, FloatArray]:
    """Sine and cosine of the parametric angles at the middle of ``nb`` equal bins of an ellipse."""
    mid = (np.arange(nb) + 0.5) * (2.0 * math.pi / nb) - math.pi
    return np.sin(mid), np.cos(mid)


def _edge_support(dist: FloatArray, angle: FloatArray, a1: float, a2: float) -> tuple[float, float]:
    """Largest smoothed edge deviation [px] and the fraction of the ellipse's perimeter the edge supports.

    Parameters
    ----------
    dist
        ``(N,)`` signed distances of the traced edge pixels from the ellipse [px], in contour order.
    angle
        ``(N,)`` their parametric angles on the ellipse [rad].
    a1, a2
        Semi-axes of the ellipse [px].

    Returns
    -------
    deviation
        Largest absolute value of ``dist`` averaged along the contour over ``_SMOOTHING`` radii
        (at least 5 pixels) [px]: the ±0.5 px quantisation of a pixel contour averages out, a bite
        or a bump by an occluder does not.
    coverage
        Perimeter fraction of the angular bins (about 3 px of arc each) that hold an edge pixel whose
        smoothed distance is at most ``_ARC_TOL``.
    """
    n = dist.size
    w = min(n, max(5, int(_SMOOTHING * math.sqrt(a1 * a2)) | 1))
    half = w // 2
    # circular moving sums of w edge pixels, centred on each pixel
    csum = np.cumsum(np.concatenate((dist[n - half :], dist, dist[: w - half - 1])))
    sums = np.empty(n)
    sums[0] = csum[w - 1]
    np.subtract(csum[w:], csum[:-w], out=sums[1:])
    np.abs(sums, out=sums)
    nb = int(min(72, max(12, math.pi * (a1 + a2) / 3.0)))
    sin, cos = _bin_directions(nb)
    near = angle[sums <= _ARC_TOL * w]
    bins = np.minimum(((near + math.pi) * (nb / (2.0 * math.pi))).astype(np.intp), nb - 1)
    supported = np.bincount(bins, minlength=nb) > 0
    arc = np.hypot(a1 * sin, a2 * cos)  # arc length of each bin (to a common factor)
    return float(sums.max()) / w, float(arc @ supported / arc.sum())


def _fit(
    image: NDArray[np.uint8],
    window: tuple[int, int, int, int],
    seed: tuple[float, float],
    colour: str,
    min_contrast: float,
    *,
    check_colours: bool = False,
) -> _Circle:
    """Trace the edge of the ``colour`` circle around ``seed`` in ``window`` (x0, y0, x1, y1) and fit an ellipse."""
    H, W = image.shape[:2]
    X0, Y0, X1, Y1 = window
    cut = X0 < 0 or Y0 < 0 or X1 > W or Y1 > H
    X0, Y0, X1, Y1 = max(X0, 0), max(Y0, 0), min(X1, W), min(Y1, H)

    def name() -> str:
        return f"the {colour} circle near (u, v) = ({seed[0]:.0f}, {seed[1]:.0f}) px"

    if X1 - X0 < 8 or Y1 - Y0 < 8:
        raise MarkerNotFound(f"{name()} lies outside the image")
    # the traced channel: G (high on the plate, low on both circle colours) for a blue circle, and
    # (G - R) / 2 + 128 for the red one, which has about twice the contrast of G alone there
    win = np.ascontiguousarray(image[Y0:Y1, X0:X1, 1])
    if colour == "red":
        red = np.ascontiguousarray(image[Y0:Y1, X0:X1, 2])
        win = np.asarray(cv2.addWeighted(win, 0.5, red, -0.5, 128.0), dtype=np.uint8)
    dark, bright, level = _otsu_mid_level(win)

    if bright - dark < min_contrast:
        raise MarkerNotFound(f"{name()}: too little contrast with the plate ({bright - dark:.0f} grey levels)")
    local = (seed[0] - X0, seed[1] - Y0)
    contour, binary = _traced(win, level, local)
    if contour is None and not cut:
        # A third brightness in the window's corners (a bright table beside a small or tilted plate)
        # pulls the whole window's Otsu level off the circle's edge: split again on the window's
        # inscribed ellipse only, which the circle and the plate around it fill.
        inscribed = _otsu_mid_level(win, mask=_inscribed(win.shape[0], win.shape[1]))
        if inscribed[1] - inscribed[0] >= min_contrast:
            again, binary_again = _traced(win, inscribed[2], local)
            if again is not None:
                contour, binary, (dark, bright, level) = again, binary_again, inscribed
    if contour is None:
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not any(cv2.pointPolygonTest(c, local, False) >= 0 for c in contours):
            raise MarkerNotFound(f"{name()}: no closed edge around the circle at full resolution")
        why = "is cut by the image border" if cut else "merges with its surroundings"
        raise MarkerNotFound(f"{name()} {why}")
    if len(contour) < 12:
        raise MarkerNotFound(f"{name()}: too small to fit ({len(contour)} edge pixels)")
    # The ellipse with the same area moments as the traced contour's polygon (exact for an ellipse).
    m = cv2.moments(contour)
    area = m["m00"]
    if area <= 0.0:
        raise MarkerNotFound(f"{name()}: degenerate edge")
    cx, cy = m["m10"] / area, m["m01"] / area
    c20, c11, c02 = m["mu20"] / area, m["mu11"] / area, m["mu02"] / area
    root = math.hypot(0.5 * (c20 - c02), c11)
    mean = 0.5 * (c20 + c02)
    a1, a2 = 2.0 * math.sqrt(mean + root), 2.0 * math.sqrt(max(mean - root, 0.0))
    th = 0.5 * math.atan2(2.0 * c11, c20 - c02)
    fill = area / (math.pi * a1 * a2) if a2 > 0.0 else 0.0
    pts = contour.reshape(-1, 2).astype(np.float64)
    c, s = math.cos(th), math.sin(th)
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    p = (dx * c + dy * s) / max(a1, 1e-12)
    q = (dy * c - dx * s) / max(a2, 1e-12)
    rho = np.sqrt(p * p + q * q)
    dist = (1.0 - 1.0 / np.maximum(rho, 1e-12)) * np.sqrt(dx * dx + dy * dy)
    rms = float(np.sqrt(np.mean(dist * dist)))
    deviation, coverage = _edge_support(dist, np.arctan2(q, p), a1, a2)
    major = (th + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    if (
        rms > _MAX_FIT_RMS
        or deviation > _MAX_EDGE_DEVIATION
        or coverage < _MIN_ARC_COVERAGE
        or not _FILL_RANGE[0] <= fill <= _FILL_RANGE[1]
    ):
        raise MarkerNotFound(
            f"{name()} is not an ellipse (edge RMS {rms:.2f} px, largest deviation {deviation:.2f} px,"
            f" arc coverage {coverage:.0%}, area ratio {fill:.3f}); partly covered or merged?"
        )
    if check_colours:
        # without the coarse search's plate check: the circle must have its colour, the rest be plate green
        u, v = round(cx), round(cy)
        inner = max(1, min(int(0.3 * a2), 4))
        core = _colour_name(
            cv2.mean(image[Y0 + v - inner : Y0 + v + inner + 1, X0 + u - inner : X0 + u + inner + 1])[:3]
        )
        plate = _colour_name(cv2.mean(image[Y0:Y1, X0:X1], mask=cv2.bitwise_not(binary))[:3])
        if core != colour or plate != "green":
            raise MarkerNotFound(f"{name()}: the traced blob is {core} on {plate}, not {colour} on green")
    # the traced pixel centres lie about 0.45 px inside the 50 % edge (measured on rendered discs)
    axes = (a1 + _EDGE_INSET, a2 + _EDGE_INSET)
    return _Circle((cx + X0, cy + Y0), axes, major, rms, fill, colour, deviation, coverage)


def _cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """z of (a - o) × (b - o); > 0 when o → a → b turns clockwise in the image (v down)."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _order(circles: list[_Circle]) -> list[_Circle]:
    """Red first, then clockwise in the image (v down); raise if the layout is not the marker's."""
    red = next(c for c in circles if c.colour == "red")
    blues = [c for c in circles if c.colour == "blue"]
    radii = [math.sqrt(c.axes[0] * c.axes[1]) for c in circles]
    if max(radii) > _MAX_RADIUS_RATIO * min(radii):
        raise MarkerNotFound(f"circle radii differ too much ({min(radii):.1f} to {max(radii):.1f} px)")
    p0 = red.centre
    diagonal = []
    for j in range(3):
        length = math.dist(p0, blues[j].centre)
        sides = [_cross(p0, blues[j].centre, blues[k].centre) / max(length, 1e-9) for k in range(3) if k != j]
        if sides[0] * sides[1] < 0 and min(abs(sides[0]), abs(sides[1])) >= _MIN_SEPARATION * length:
            diagonal.append(j)
    if len(diagonal) != 1:
        raise MarkerNotFound("ambiguous order: no single blue circle lies diagonally opposite the red one")
    j = diagonal[0]
    p2 = blues[j]
    a, b = (blues[k] for k in range(3) if k != j)
    # clockwise from red: red → p1 → p2 turns clockwise
    p1, p3 = (a, b) if _cross(p0, a.centre, p2.centre) > 0 else (b, a)
    # the other diagonal must separate the red circle from its partner, too (convex quadrilateral)
    if _cross(p1.centre, p3.centre, p0) * _cross(p1.centre, p3.centre, p2.centre) >= 0:
        raise MarkerNotFound("the four circles do not form a convex quadrilateral")
    ordered = [red, p1, p2, p3]
    side = sum(math.dist(ordered[k].centre, ordered[(k + 1) % 4].centre) for k in range(4)) / 4.0
    ratio = side / (sum(radii) / 4.0)
    if not _SIDE_RADIUS_RANGE[0] <= ratio <= _SIDE_RADIUS_RANGE[1]:
        lo, hi = _SIDE_RADIUS_RANGE
        raise MarkerNotFound(f"circle spacing {side:.1f} px is {ratio:.2f} radii, expected {lo}-{hi}")
    _check_plane(ordered)
    return ordered


@functools.lru_cache(maxsize=1)
def _texture_circles() -> tuple[NDArray[np.float32], FloatArray]:
    """The texture's circle centres ``(4, 2)`` [texture px] and their conics ``(4, 3, 3)``."""
    geo = marker1_geometry()
    c0, r0 = geo.texture_centres[:, 0], geo.texture_centres[:, 1]
    Q = np.zeros((4, 3, 3))
    Q[:, 0, 0] = Q[:, 1, 1] = 1.0
    Q[:, 0, 2] = Q[:, 2, 0] = -c0
    Q[:, 1, 2] = Q[:, 2, 1] = -r0
    Q[:, 2, 2] = c0 * c0 + r0 * r0 - geo.texture_radii**2
    return geo.texture_centres.astype(np.float32), Q


def _circle_images(target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The images of the marker's circles by the homography that maps their centres onto ``target`` (4, 2) [px].

    Returns
    -------
    centres
        ``(4, 2)`` centres of the image ellipses [px].
    axes
        ``(4, 2)`` their semi-axes, major first [px]; NaN where an image is not an ellipse.
    """
    texture, Q = _texture_circles()
    Hi = cv2.getPerspectiveTransform(target.astype(np.float32), texture)  # image -> texture
    out = []
    for (a, b, g), (_, d, h), (_, _, f) in (Hi.T @ Q @ Hi).tolist():
        det = a * d - b * b
        if det == 0.0:
            raise np.linalg.LinAlgError("singular conic")
        x, y = (b * h - d * g) / det, (b * g - a * h) / det
        level = -(f + g * x + h * y)
        major = minor = math.nan
        if det > 0.0 and level * a > 0.0:  # an ellipse: a real, bounded conic
            half = 0.5 * (a + d) / level
            root = math.sqrt(max(half * half - det / (level * level), 0.0))
            major, minor = 1.0 / math.sqrt(half - root), 1.0 / math.sqrt(half + root)
        out.append((x, y, major, minor))
    arr = np.array(out)
    return arr[:, :2], arr[:, 2:]


def _check_plane(ordered: list[_Circle]) -> None:
    """The four ellipses must be one view of the marker's four equal circles on a plane.

    The plane homography from the texture's circles to the image is fixed by the four ellipse
    centres (corrected once for the perspective bias); it predicts each circle's image ellipse, whose
    semi-axes must match the measured ones within ``_MAX_AXIS_MISMATCH``.
    """
    measured = np.array([c.centre for c in ordered])
    target = measured.copy()
    try:
        centres, _ = _circle_images(target)
        target += measured - centres  # one correction of the perspective bias: axes within 0.25 px
        _, axes = _circle_images(target)
    except (np.linalg.LinAlgError, cv2.error):
        raise MarkerNotFound("the four circles are not a view of the marker's plane (degenerate homography)") from None
    found = np.array([c.axes for c in ordered])
    excess = np.abs(found - axes) - (_MAX_AXIS_MISMATCH[0] + _MAX_AXIS_MISMATCH[1] * axes)
    excess[~np.isfinite(excess)] = np.inf
    if excess.max() > 0.0:
        k = int(excess.max(axis=1).argmax())
        raise MarkerNotFound(
            f"circle {k} (red first, then clockwise) has semi-axes {found[k, 0]:.1f}, {found[k, 1]:.1f} px where the"
            f" plane through the four centres puts {axes[k, 0]:.1f}, {axes[k, 1]:.1f} px: not one view of the marker"
        )


def _options(downsample: object, min_radius: object, min_contrast: object) -> tuple[int, float, float]:
    """The checked ``downsample``, ``min_radius`` [px] and ``min_contrast`` [grey levels] of `detect_marker1`."""
    f = whole(downsample, "downsample", what="the coarse search's shrink factor 1, 2 or 4")
    if f not in (1, 2, 4):
        raise RangeError(f"downsample: expected 1, 2 or 4, got {f}")
    radius = real(min_radius, "min_radius", units="px", least=2.0)
    contrast = real(min_contrast, "min_contrast", units="grey levels", least=0.0, most=255.0)
    return f, radius, contrast


def detect_marker1(
    image: NDArray[np.uint8],
    *,
    roi: Sequence[float] | None = None,
    downsample: int = 4,
    min_radius: float = 10.0,
    min_contrast: float = 10.0,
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
        Smallest difference between plate and circle in the channel the edge
        is traced in (G for a blue circle, (G − R)/2 + 128 for the red one)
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
        If ``image`` is not an ``(H, W, 3)`` uint8 array or an argument has the wrong type
        (``min_radius="10"``, ``roi="all"``).
    RangeError
        If an option is out of range: ``downsample`` not 1, 2 or 4, ``min_radius`` < 2 px,
        ``min_contrast`` outside 0-255, an empty ``roi``.
    NonFiniteError
        If a number is NaN or inf.
    """
    t0 = time.perf_counter()
    img = _check_image(image)
    f, min_radius, min_contrast = _options(downsample, min_radius, min_contrast)
    H, W = img.shape[:2]
    x, y, w, h = (0, 0, W, H) if roi is None else _check_roi(roi, W, H)
    wc, hc = (w // f) * f, (h // f) * f
    small = _shrink(img[y : y + hc, x : x + wc], f)
    min_area = 0.5 * math.pi * (min_radius / f) ** 2
    try:
        chosen = _classified(small, min_area, f)
    except MarkerNotFound as first:
        # A colour cast (a camera's fixed white balance, tungsten light) moves the plate and the
        # circles out of their hue windows: classify once more on a grey-world balanced copy. Only
        # the coarse colour classes change; the sub-pixel fits below run on the image as it is.
        balanced = _grey_world(small)
        found = None
        if balanced is not None:
            with contextlib.suppress(MarkerNotFound):
                found = _classified(balanced, min_area, f)
        if found is None:
            # Then a washed-out image: its saturation doubled (computed only now it is needed).
            pale = _saturated(small if balanced is None else balanced)
            if pale is None:
                raise first from None
            try:
                found = _classified(pale, min_area, f)
            except MarkerNotFound:
                raise first from None
        chosen = found
    try:
        circles = [_refine(img, hole, f, x, y, min_contrast) for hole in chosen]
    except MarkerNotFound as refused:
        # A cast shadow across a circle or the plate around it gives its window three brightness
        # levels and no single level traces the edge; each channel's share of the pixel's brightness
        # (chromaticity) does not change under a shadow: trace once more in it. Its noise is larger,
        # so a frame the checks refuse on the image as it is (a bite, glare, a cut circle, noise) is
        # refused again here.
        chroma = _chromaticity(img)
        try:
            circles = [_refine(chroma, hole, f, x, y, min_contrast) for hole in chosen]
        except MarkerNotFound:
            raise refused from None  # the image's own reason, not the retry's
    ordered = _order(circles)
    return _detection(ordered, t0, (x, y, w, h))


def _chromaticity(img: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Each channel's share of the pixel's B + G + R, scaled so that a grey pixel keeps its level
    at mid-grey (× 382 ≈ 1.5 × 255), as uint8: brightness (a shadow, the light's falloff) drops out."""
    c = img.astype(np.float32)
    total = c.sum(axis=2, keepdims=True)
    total = np.maximum(total, 1.0)
    return np.asarray(np.clip(c / total * 382.0, 0.0, 255.0), dtype=np.uint8)


def _classified(small: NDArray[np.uint8], min_area: float, f: int) -> list[_Hole]:
    """The red and three blue holes of one green plate in the shrunk image (or `MarkerNotFound`)."""
    holes, n_green = _holes(small, min_area)
    if n_green < 4 * min_area:
        raise MarkerNotFound(
            f"no green plate: {n_green} green pixels at 1/{f} scale, fewer than four circles of the "
            f"smallest size looked for would cover ({4 * min_area:.0f}: min_radius)"
        )
    return _select(holes)


#: A white-balance gain outside this range is not a colour cast to undo (a scene of one colour).
_BALANCE_RANGE = (0.4, 2.5)


#: A washed-out photo (a low-saturation print, haze, an over-exposed camera) is classified once more
#: with its saturation scaled by this factor (clipped at 255).
_SATURATION_BOOST = 2.0


def _saturated(small: NDArray[np.uint8]) -> NDArray[np.uint8] | None:
    """The image with its HSV saturation doubled (for the coarse colour classes only), or None when
    its colours are saturated already (the median saturation above half the scale)."""
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    sat = hsv[:, :, 1]
    if float(np.median(sat)) > 127.0:
        return None
    hsv[:, :, 1] = np.clip(sat.astype(np.float32) * _SATURATION_BOOST, 0.0, 255.0).astype(np.uint8)
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), dtype=np.uint8)


def _grey_world(small: NDArray[np.uint8]) -> NDArray[np.uint8] | None:
    """The image with each channel scaled to the same mean (grey-world white balance), or None when
    it is balanced already (every gain within 5 %) or the gains are implausible for a cast."""
    means = small.reshape(-1, 3).mean(axis=0)
    if not (means > 1.0).all():
        return None
    gains = means.mean() / means
    if (np.abs(gains - 1.0) < 0.05).all() or not ((gains > _BALANCE_RANGE[0]) & (gains < _BALANCE_RANGE[1])).all():
        return None
    return np.asarray(np.clip(small * gains, 0.0, 255.0), dtype=np.uint8)


def _detection(ordered: list[_Circle], t0: float, roi: tuple[int, int, int, int]) -> Detection:
    det = Detection(
        centres=np.array([c.centre for c in ordered]),
        axes=np.array([c.axes for c in ordered]),
        angles=np.array([c.angle for c in ordered]),
        fit_rms=np.array([c.rms for c in ordered]),
        fill_ratio=np.array([c.fill for c in ordered]),
        edge_deviation=np.array([c.deviation for c in ordered]),
        arc_coverage=np.array([c.coverage for c in ordered]),
        elapsed=time.perf_counter() - t0,
        roi=roi,
    )
    for arr in (det.centres, det.axes, det.angles, det.fit_rms, det.fill_ratio, det.edge_deviation, det.arc_coverage):
        arr.setflags(write=False)
    return det


def refit_marker1(
    image: NDArray[np.uint8],
    centres: ArrayLike,
    axes: ArrayLike,
    *,
    motion: float = 0.35,
    min_contrast: float = 10.0,
) -> Detection:
    """Find the four circles again near where they are expected, skipping the coarse search.

    Each circle's edge is traced in a window around its expected centre, which
    must lie inside the circle in ``image``; the traced blob must have the
    circle's colour and be surrounded by plate green, and the four must pass
    the same layout checks as in `detect_marker1`.  About half the cost
    of a full-frame detection.

    Parameters
    ----------
    image
        ``(H, W, 3)`` uint8 BGR image.
    centres
        ``(4, 2)`` expected centres [px], detector order (red first).
    axes
        ``(4, 2)`` expected semi-axes [px] (major, minor), e.g. from the last
        `Detection`.
    motion
        How far a circle may have moved from ``centres``, as a fraction of its
        major semi-axis (the search window grows with it).
    min_contrast
        As in `detect_marker1`.

    Returns
    -------
    Detection
        ``roi`` is the box around the four search windows.

    Raises
    ------
    MarkerNotFound
        If a circle is not where it was expected (then search with
        `detect_marker1`).
    ShapeError
        If ``image``, ``centres`` or ``axes`` has the wrong shape, or an option the wrong type.
    RangeError
        If a semi-axis is not > 0, ``motion`` < 0 or ``min_contrast`` outside 0-255.
    NonFiniteError
        If ``centres`` or ``axes`` holds NaN or inf, or an option is NaN or inf.
    """
    t0 = time.perf_counter()
    img = _check_image(image)
    uv = as_float_array(centres, "centres", (4, 2), units="[px]")
    ab = as_float_array(axes, "axes", (4, 2), units="[px]")
    if (ab <= 0.0).any():
        raise RangeError(f"axes: expected semi-axes > 0 px, got {ab.tolist()}")
    motion = real(motion, "motion", least=0.0)
    min_contrast = real(min_contrast, "min_contrast", units="grey levels", least=0.0, most=255.0)
    circles = []
    boxes = []
    for k in range(4):
        major = float(ab[k].max())
        half = major * (1.25 + motion) + 4.0
        cu, cv = float(uv[k, 0]), float(uv[k, 1])
        window = (math.floor(cu - half), math.floor(cv - half), math.ceil(cu + half) + 1, math.ceil(cv + half) + 1)
        boxes.append(window)
        colour = "red" if k == 0 else "blue"
        circles.append(_fit(img, window, (cu, cv), colour, min_contrast, check_colours=True))
    ordered = _order(circles)
    if any(o is not c for o, c in zip(ordered, circles, strict=True)):
        raise MarkerNotFound("the circles found near the expected centres are not in the expected order")
    H, W = img.shape[:2]
    x0, y0 = max(min(b[0] for b in boxes), 0), max(min(b[1] for b in boxes), 0)
    x1, y1 = min(max(b[2] for b in boxes), W), min(max(b[3] for b in boxes), H)
    return _detection(ordered, t0, (x0, y0, x1 - x0, y1 - y0))


class MarkerTracker(FixedSettings):
    """Detect Marker1 frame after frame, looking where it was first.

    Each frame tries, in turn: (1) `refit_marker1` around the centres
    predicted from the last two detections (constant image velocity), (2)
    `detect_marker1` in a search region around the last detection, (3)
    `detect_marker1` on the full frame.  Every path runs the same
    checks, so a frame is either found correctly or refused.

    Parameters
    ----------
    margin
        Search-region margin around the last four ellipses, as a fraction of
        the mean distance between neighbouring centres (the plate's green
        border is about 0.34 of it, plus the motion between frames).
    refit
        Whether to try step (1).
    downsample, min_radius, min_contrast
        Passed to `detect_marker1`.  In the search region the shrink
        factor is lowered automatically when the circles get small.

    Attributes
    ----------
    last
        The last successful detection, or None.
    refits, roi_hits, full_searches
        How many frames were found by each step.

    Raises
    ------
    ShapeError, RangeError, NonFiniteError
        If an option has the wrong type, is out of range (``margin`` <= 0, and as in
        `detect_marker1`), or is NaN or inf.

    Notes
    -----
    The options are checked and fixed when the tracker is built: assigning one raises
    `AttributeError`; build a new tracker.
    """

    _settings = ("margin", "refit", "downsample", "min_radius", "min_contrast")

    def __init__(
        self,
        *,
        margin: float = 0.75,
        refit: bool = True,
        downsample: int = 4,
        min_radius: float = 10.0,
        min_contrast: float = 10.0,
    ) -> None:
        self.margin = real(margin, "margin", above=0.0)
        self.refit = flag(refit, "refit")
        self.downsample, self.min_radius, self.min_contrast = _options(downsample, min_radius, min_contrast)
        self.last: Detection | None = None
        self._previous: Detection | None = None
        self.refits = 0
        self.roi_hits = 0
        self.full_searches = 0

    def reset(self) -> None:
        """Forget the last detections: the next frame is searched in full."""
        self.last = None
        self._previous = None

    def predicted_centres(self) -> FloatArray | None:
        """Where the circles are expected in the next frame (constant image velocity).

        Returns
        -------
        ndarray or None
            ``(4, 2)`` centres [px], or None without a previous detection.
        """
        if self.last is None:
            return None
        if self._previous is None:
            return self.last.centres.copy()
        return 2.0 * self.last.centres - self._previous.centres

    def search_region(self) -> tuple[int, int, int, int] | None:
        """The region searched in step (2).

        Returns
        -------
        tuple of int or None
            ``(x, y, width, height)`` [px], or None without a previous detection.
        """
        if self.last is None:
            return None
        u0, v0, u1, v1 = self.last.bounding_box()
        c = self.last.centres
        side = float(np.mean(np.hypot(*(np.roll(c, -1, axis=0) - c).T)))
        pad = self.margin * side + 4.0
        x0, y0 = math.floor(u0 - pad), math.floor(v0 - pad)
        return x0, y0, math.ceil(u1 + pad) - x0, math.ceil(v1 + pad) - y0

    def _found(self, det: Detection) -> Detection:
        self._previous, self.last = self.last, det
        return det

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
            If the marker is not in the frame (the tracker then forgets it).
        """
        last = self.last
        if last is not None:
            predicted = self.predicted_centres()
            if self.refit and predicted is not None:
                try:
                    det = refit_marker1(image, predicted, last.axes, min_contrast=self.min_contrast)
                except MarkerNotFound as exc:
                    log.debug("marker not near its predicted centres (%s)", exc)
                else:
                    self.refits += 1
                    return self._found(det)
            roi = self.search_region()
            small = float(last.axes[:, 1].min())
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
                self.roi_hits += 1
                return self._found(det)
        self.full_searches += 1
        self._previous = None
        try:
            det = detect_marker1(
                image, downsample=self.downsample, min_radius=self.min_radius, min_contrast=self.min_contrast
            )
        except MarkerNotFound:
            self.reset()
            raise
        self.last = det
        return det
