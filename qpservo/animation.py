"""Animations of servo runs: the camera's view as it servos, beside the arm (matplotlib, headless).

`animate_run` replays one or more `Trace` runs frame by frame: on the left the camera's view
(the marker rendered by `qpservo.vision.render_view` from the camera and marker poses of each
step, the target crosses, the tracked points' trails and the image border), on the right the arm
as a stick figure through Pinocchio's joint frames, with the camera's field of view and the marker
plate. Several runs (the 2016 baseline against the QP, say) are stacked one row a run, frame for
frame, so they can be compared at the same time.

It writes a GIF through matplotlib's `~matplotlib.animation.PillowWriter` (Pillow), or an MP4
through ffmpeg where ffmpeg is installed. Importing this module imports matplotlib;
``import qpservo`` does not, and OpenCV (`qpservo.vision`) is imported only when a run is animated.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import RangeError, ShapeError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .camera import Camera
    from .robot import Robot
    from .trace import Trace

__all__ = ["ANIMATION_FORMATS", "animate_run", "frame_camera_poses", "stick_figure"]

ANIMATION_FORMATS = (".gif", ".mp4")
"""File suffixes `animate_run` writes: ``.gif`` (Pillow) and ``.mp4`` (ffmpeg, where installed)."""

#: Colours of the tracked points (trails and dots), cycled.
_POINT_COLOURS = ("#ff00ff", "#ffd700", "#00e5ff", "#ff8c00", "#ffffff")
#: Colours of a GIF frame's palette.
_GIF_COLOURS = 64
#: Depth of the drawn field-of-view pyramid [m].
_FRUSTUM_DEPTH = 0.35


def frame_camera_poses(trace: Trace, robot: Robot) -> np.ndarray:
    """The camera pose from which each step's measurement was taken.

    Step k measures with the robot where step k − 1 left it (``trace.q0`` for step 0), and then
    moves to ``trace.q[k]``; this is the pose of that measurement, the one a frame of the
    animation shows.

    Parameters
    ----------
    trace
        The run.
    robot
        The robot it ran on.

    Returns
    -------
    numpy.ndarray
        ``(K, 4, 4)`` world-from-camera (optical frame) transforms [m].
    """
    before = np.vstack([trace.q0[None, :], trace.q[:-1]])
    return np.stack([robot.camera_pose(q) for q in before])


def stick_figure(robot: Robot, q: ArrayLike) -> np.ndarray:
    """The arm as a polyline through its joint origins, out to the camera.

    Parameters
    ----------
    robot
        The robot; its Pinocchio model (``robot.model``) gives the joint frames.
    q
        ``(nq,)`` configuration [rad].

    Returns
    -------
    numpy.ndarray
        ``(J + 1, 3)`` world positions [m]: the world origin (the base), each joint's origin
        (``data.oMi`` after `pinocchio.forwardKinematics`, in the model's order) and the
        camera's optical centre.
    """
    import pinocchio as pin

    qa = robot.check_q(q)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, qa)
    joints = [np.array(data.oMi[i].translation) for i in range(robot.model.njoints)]
    return np.vstack([*joints, robot.camera_pose(qa)[:3, 3]])


def _resolve_marker_poses(trace: Trace, marker_poses: ArrayLike | str | PathLike[str] | None) -> np.ndarray:
    from .sequences import load_sequence

    if marker_poses is None:
        name = trace.params.get("sequence")
        if not isinstance(name, str) or name in ("array", "static"):
            raise ShapeError(
                f"marker_poses: the trace's sequence is {name!r}; pass the (K, 4, 4) marker poses it ran with"
            )
        poses = load_sequence(name)
    elif isinstance(marker_poses, (str, PathLike)):
        poses = load_sequence(marker_poses)
    else:
        poses = np.asarray(marker_poses, dtype=float)
        if poses.shape == (4, 4):
            poses = np.repeat(poses[None], trace.steps, axis=0)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ShapeError(f"marker_poses: expected shape (K, 4, 4), got {poses.shape}")
    if poses.shape[0] < trace.steps:
        raise ShapeError(f"marker_poses: the trace has {trace.steps} steps but only {poses.shape[0]} marker poses")
    return poses[: trace.steps]


def _resolve_points(trace: Trace, points: ArrayLike | None) -> np.ndarray:
    from .sequences import marker_points

    if points is None:
        n = trace.pixels.shape[1]
        try:
            pts = marker_points(int(trace.params.get("points") or n))
        except (ShapeError, RangeError, TypeError, ValueError):
            raise ShapeError(
                "points: the trace does not say which marker points it tracked; pass them, (N, 3) [m]"
            ) from None
    else:
        pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] != trace.pixels.shape[1]:
        raise ShapeError(f"points: expected shape ({trace.pixels.shape[1]}, 3) [m], got {pts.shape}")
    return pts


def _project(camera: Camera, camera_pose: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Pixels of world points; NaN for points behind the camera."""
    local = (world - camera_pose[:3, 3]) @ camera_pose[:3, :3]
    uv, _ = camera.project(np.where(local[:, 2:3] > 1e-6, local, np.nan))
    return np.asarray(uv, dtype=float)


def _writer(path: Path, fps: Any) -> Any:
    """A movie writer whose frames are the canvas as last blitted (no redraw of the static parts)."""
    from matplotlib import animation
    from PIL import Image

    if path.suffix.lower() == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RangeError(f"path: {str(path)!r} needs ffmpeg, which is not installed here; write a .gif instead")

        class Mp4Writer(animation.FFMpegWriter):
            """ffmpeg through a pipe, fed the canvas' RGBA buffer."""

            def grab_frame(self, **savefig_kwargs: Any) -> None:
                me: Any = self
                me._proc.stdin.write(bytes(me.fig.canvas.buffer_rgba()))

        return Mp4Writer(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])

    class GifWriter(animation.PillowWriter):
        """matplotlib's PillowWriter fed the canvas' buffer, quantised without dithering (flat, small)."""

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            me: Any = self
            canvas = me.fig.canvas
            size = canvas.get_width_height(physical=True)
            frame = Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")
            me._frames.append(
                frame.quantize(colors=_GIF_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            )

    return GifWriter(fps=fps)


class _Row:
    """The artists of one run: the camera view (left) and the arm (right)."""

    def __init__(
        self,
        fig: Figure,
        cells: tuple[Any, Any],
        trace: Trace,
        label: str,
        camera: Camera,
        poses: np.ndarray,
        points: np.ndarray,
        cam_poses: np.ndarray,
        sticks: np.ndarray,
        *,
        trail: int | None,
        scale: int,
        arm_box: tuple[np.ndarray, np.ndarray],
        view: tuple[float, float],
    ) -> None:
        from matplotlib.patches import Rectangle

        from .vision import marker1_plate_corners

        self.trace, self.camera, self.poses, self.points = trace, camera, poses, points
        self.cam_poses, self.sticks = cam_poses, sticks
        self.trail, self.scale, self.label = trail, scale, label
        self.plate = marker1_plate_corners()
        w, h = int(camera.width or 0), int(camera.height or 0)
        self.size = (w, h)
        self.frame = np.empty((h, w, 3), dtype=np.uint8)
        self.base_z = float(arm_box[0][2])

        ax_img = fig.add_subplot(cells[0])
        ax_arm = fig.add_subplot(cells[1], projection="3d")
        self.ax_img, self.ax_arm = ax_img, ax_arm
        self.margin = 0.2 * w
        ax_img.set_facecolor("0.95")
        ax_img.set_xlim(-0.5 - self.margin, w - 0.5 + self.margin)
        ax_img.set_ylim(h - 0.5 + self.margin, -0.5 - self.margin)
        ax_img.set_aspect("equal")
        ax_img.set_xticks(np.linspace(0, w, 5))
        ax_img.set_yticks(np.linspace(0, h, 4))
        ax_img.set_xlabel("u [px]", fontsize="x-small", labelpad=1)
        ax_img.set_ylabel("v [px]", fontsize="x-small", labelpad=1)
        ax_img.tick_params(labelsize="xx-small", pad=1, length=2)
        # The dynamic artists (animated: drawn over a cached background each frame), bottom to top.
        dyn: list[Any] = []
        self.image = ax_img.imshow(
            np.zeros((-(-h // scale), -(-w // scale), 3), dtype=np.uint8),
            extent=(-0.5, w - 0.5, h - 0.5, -0.5),
            interpolation="nearest",
            animated=True,
        )
        dyn.append(self.image)
        dyn.append(ax_img.add_patch(Rectangle((-0.5, -0.5), w, h, fill=False, edgecolor="k", linewidth=1.0)))
        n = points.shape[0]
        colours = [_POINT_COLOURS[j % len(_POINT_COLOURS)] for j in range(n)]
        self.trails = [ax_img.plot([], [], color=c, linewidth=1.4)[0] for c in colours]
        dyn += self.trails
        dyn += ax_img.plot(
            trace.target[:, 0], trace.target[:, 1], linestyle="none", marker="+", markersize=10, mew=1.6, color="k"
        )
        self.dots = [
            ax_img.plot([], [], linestyle="none", marker="o", markersize=5.0, color=c, mec="k", mew=0.7)[0]
            for c in colours
        ]
        dyn += self.dots
        self.outside = ax_img.plot([], [], linestyle="none", marker="x", markersize=7, mew=1.8, color="red")[0]
        self.lost_text = ax_img.text(
            0.5, 0.985, "", transform=ax_img.transAxes, ha="center", va="top", color="red", fontweight="bold"
        )
        self.title = ax_img.set_title(" ", fontsize="x-small", loc="left", pad=2)
        dyn += [self.outside, self.lost_text, self.title]

        lo, hi = arm_box
        ax_arm.set_xlim(lo[0], hi[0])
        ax_arm.set_ylim(lo[1], hi[1])
        ax_arm.set_zlim(lo[2], hi[2])
        ax_arm.set_box_aspect(tuple(hi - lo), zoom=1.15)
        ax_arm.view_init(elev=view[0], azim=view[1])
        for axis, name in zip((ax_arm.xaxis, ax_arm.yaxis, ax_arm.zaxis), "xyz", strict=True):
            axis.set_major_locator(_locator())
            axis.set_label_text(f"{name} [m]", fontsize="xx-small")
            axis.labelpad = -8
        ax_arm.tick_params(labelsize="xx-small", pad=-3)
        ax_arm.set_title(label, fontsize="small", fontweight="bold", pad=0)
        self.frustum = ax_arm.plot([], [], [], color="tab:cyan", linewidth=0.8)[0]
        self.plate_line = ax_arm.plot([], [], [], color="k", linewidth=1.2)[0]
        self.marker_pts = ax_arm.plot([], [], [], linestyle="none", marker="o", markersize=2.5, color="#ff00ff")[0]
        self.arm = ax_arm.plot([], [], [], color="0.25", linewidth=2.6, marker="o", markersize=3.0, mfc="0.7")[0]
        dyn += [self.frustum, self.plate_line, self.marker_pts, self.arm]
        for artist in dyn:
            artist.set_animated(True)
        self.dynamic = dyn

    def update(self, k: int) -> None:
        """Set every dynamic artist to step ``k``."""
        from .vision import render_view

        trace, camera = self.trace, self.camera
        T, P = self.cam_poses[k], self.poses[k]
        w, h = self.size
        render_view(camera, T, P, out=self.frame)
        self.image.set_data(self.frame[:: self.scale, :: self.scale, ::-1])
        first = 0 if self.trail is None else max(0, k + 1 - self.trail)
        for j, (trail, dot) in enumerate(zip(self.trails, self.dots, strict=True)):
            uv = trace.pixels[first : k + 1, j, :]
            trail.set_data(uv[:, 0], uv[:, 1])
            now = trace.pixels[k, j, :]
            if np.isfinite(now).all():
                dot.set_data([now[0]], [now[1]])
            else:
                dot.set_data([], [])
        if trace.lost[k]:
            world = self.points @ P[:3, :3].T + P[:3, 3]
            uv = _project(camera, T, world)
            m = self.margin
            uv = np.clip(uv, [-0.5 - 0.9 * m, -0.5 - 0.9 * m], [w - 0.5 + 0.9 * m, h - 0.5 + 0.9 * m])
            self.outside.set_data(uv[:, 0], uv[:, 1])
            self.lost_text.set_text("marker lost: the robot holds still")
        else:
            self.outside.set_data([], [])
            self.lost_text.set_text("")
        err = trace.step_error[k]
        err_text = f"error {err:.0f} px" if np.isfinite(err) else "no measurement"
        self.title.set_text(f"camera view: t = {trace.t[k]:.2f} s (step {k}), {err_text}")

        stick = self.sticks[k].copy()
        stick[0, 2] = self.base_z  # the base: drawn down to the floor of the box
        self.arm.set_data_3d(stick[:, 0], stick[:, 1], stick[:, 2])
        centre = T[:3, 3]
        corners_uv = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]) - 0.5
        rays = np.column_stack(
            [(corners_uv[:, 0] - camera.cx) / camera.fx, (corners_uv[:, 1] - camera.cy) / camera.fy, np.ones(4)]
        )
        far = centre + (_FRUSTUM_DEPTH * rays) @ T[:3, :3].T
        cone = np.array([centre, far[0], far[1], centre, far[2], far[3], centre, far[0], far[3], far[2], far[1]])
        self.frustum.set_data_3d(cone[:, 0], cone[:, 1], cone[:, 2])
        plate = self.plate @ P[:3, :3].T + P[:3, 3]
        plate = np.vstack([plate, plate[:1]])
        self.plate_line.set_data_3d(plate[:, 0], plate[:, 1], plate[:, 2])
        marks = self.points @ P[:3, :3].T + P[:3, 3]
        self.marker_pts.set_data_3d(marks[:, 0], marks[:, 1], marks[:, 2])

    def draw(self) -> None:
        """Draw the dynamic artists over the restored background."""
        for artist in self.dynamic:
            artist.axes.draw_artist(artist)


def _locator() -> Any:
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=3)


def _arm_box(runs: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One box [m] around every run's arm (above its base joint), view cone and marker, a little padded."""
    from .vision import marker1_plate_corners

    plate = marker1_plate_corners()
    chunks = []
    for sticks, cam_poses, poses in runs:
        chunks.append(sticks[:, 1:].reshape(-1, 3))
        chunks.append(cam_poses[:, :3, 3] + _FRUSTUM_DEPTH * cam_poses[:, :3, 2])
        chunks.append((plate[None] @ np.swapaxes(poses[:, :3, :3], 1, 2) + poses[:, None, :3, 3]).reshape(-1, 3))
    allp = np.vstack(chunks)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.05 * float((hi - lo).max()) + 0.02
    return lo - pad, hi + pad


def animate_run(
    trace: Trace | Sequence[Trace],
    robot: Robot,
    camera: Camera,
    marker_poses: ArrayLike | str | PathLike[str] | None = None,
    *,
    path: str | PathLike[str],
    points: ArrayLike | None = None,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    fps: float = 12.0,
    stride: int = 1,
    trail: int | None = None,
    scale: int = 4,
    width: float = 8.5,
    dpi: float = 80.0,
    view: tuple[float, float] = (18.0, -35.0),
    progress: bool = True,
) -> Path:
    """Animate servo runs: the camera's view beside the arm, one row a run, written as GIF or MP4.

    Frame k shows step k's measurement: the marker at its pose k, rendered by
    `qpservo.vision.render_view` from the camera pose where step k − 1 left the robot
    (`frame_camera_poses`); the measured points with their trails, the target pixels as black
    crosses and the image border, in a margin of 20 % around the image; on a lost step, where the
    points are (red crosses, clipped to the margin) and "marker lost". Beside it, the arm at that
    pose as a stick figure through its joint frames (`stick_figure`), the camera's view cone out to
    0.35 m, the marker plate and the tracked points.

    The static parts of a frame (axes, ticks, labels) are drawn once; each frame redraws only
    what moves: a 167-step run of two rows takes about 15 s (10 s of CPU time).

    Parameters
    ----------
    trace
        One run, or several (same number of steps) to show one above the other.
    robot, camera
        The robot and camera the runs used (``Robot.camera_pose`` gives the camera's pose; the
        camera needs an image size).
    marker_poses
        ``(K, 4, 4)`` world-from-marker poses the runs followed, one a step (or one ``(4, 4)``
        pose for a static scene), or a sequence name or motion file; default the sequence named
        in ``trace.params["sequence"]``.
    path
        Output file: ``.gif`` (Pillow, through matplotlib's ``PillowWriter``) or ``.mp4`` (ffmpeg,
        only where it is installed). Missing parent folders are created.
    points
        ``(N, 3)`` tracked points in the Marker frame [m]; default `qpservo.sequences.marker_points`
        of ``trace.params["points"]``.
    labels
        One name a run; default each run's solver.
    title
        Title over the frames; default the sequence, points and ΔT [ms].
    fps
        Frames per second of the output [1/s]; a frame is one step, so the default 12 plays a
        ΔT = 10 ms run 8.3 times slower than real time.
    stride
        Draw every ``stride``-th step (the last step is always drawn).
    trail
        Steps of trail behind each point; default the whole run so far.
    scale
        The rendered view is subsampled by this factor for display (speed and size).
    width
        Figure width [in]; the height follows from the number of runs.
    dpi
        Resolution [dots per inch]: frames are ``width · dpi`` pixels wide (680 by default).
    view
        Elevation and azimuth of the arm's view [deg].
    progress
        Show a progress bar (tqdm) on stderr.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ShapeError
        If no run is given, runs differ in length, or the marker poses or points do not fit.
    RangeError
        If the suffix is not ``.gif`` or ``.mp4``, MP4 is asked for without ffmpeg, the camera has
        no image size, or ``fps``, ``stride``, ``scale``, ``width``, ``dpi`` or ``trail`` is not
        positive.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from tqdm import tqdm

    traces = [trace] if not isinstance(trace, Sequence) else list(trace)
    if not traces:
        raise ShapeError("trace: expected at least one run")
    steps = traces[0].steps
    if any(tr.steps != steps for tr in traces):
        raise ShapeError(f"trace: the runs must have the same number of steps, got {[tr.steps for tr in traces]}")
    names = [str(tr.params.get("solver", f"run {i}")) for i, tr in enumerate(traces)] if labels is None else labels
    if len(names) != len(traces):
        raise ShapeError(f"labels: expected {len(traces)} labels, one per run, got {len(names)}")
    out = Path(path)
    if out.suffix.lower() not in ANIMATION_FORMATS:
        raise RangeError(f"path: expected a file name ending in one of {ANIMATION_FORMATS}, got {str(path)!r}")
    if camera.width is None or camera.height is None:
        raise RangeError("camera: expected a camera with an image size (width, height) to render its view")
    for value, name in ((fps, "fps"), (stride, "stride"), (scale, "scale"), (dpi, "dpi"), (width, "width")):
        if not np.isfinite(value) or value <= 0:
            raise RangeError(f"{name}: expected a positive number, got {value!r}")
    if int(stride) != stride or int(scale) != scale:
        raise RangeError(f"stride, scale: expected whole numbers, got {stride!r}, {scale!r}")
    if trail is not None and (int(trail) != trail or trail < 1):
        raise RangeError(f"trail: expected a whole number of steps >= 1 or None, got {trail!r}")
    poses = [_resolve_marker_poses(tr, marker_poses) for tr in traces]
    pts = [_resolve_points(tr, points) for tr in traces]
    writer = _writer(out, float(fps))

    # Each frame shows the robot where the step's measurement saw it: where step k − 1 left it.
    cam_poses = [frame_camera_poses(tr, robot) for tr in traces]
    sticks = [np.stack([stick_figure(robot, q) for q in np.vstack([tr.q0[None, :], tr.q[:-1]])]) for tr in traces]
    box = _arm_box(list(zip(sticks, cam_poses, poses, strict=True)))

    row_height = 0.4 * width + 0.1
    top = 0.42
    fig = Figure(figsize=(width, row_height * len(traces) + top), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    height = row_height * len(traces) + top
    grid = fig.add_gridspec(
        len(traces),
        2,
        width_ratios=(1.0, 1.0),
        left=0.06,
        right=0.99,
        bottom=0.3 / height,
        top=1.0 - top / height,
        wspace=0.02,
        hspace=0.22,
    )
    first = traces[0]
    default = (
        f"{first.params.get('sequence', '')} sequence, {first.pixels.shape[1]} points, ΔT = {first.dt * 1e3:g} ms: "
        "the camera's view (+ targets, lines: trails) and the arm"
    )
    fig.suptitle(default if title is None else title, fontsize="small", y=1.0 - 0.08 / height, va="top")
    rows = [
        _Row(
            fig,
            (grid[i, 0], grid[i, 1]),
            tr,
            name,
            camera,
            poses[i],
            pts[i],
            cam_poses[i],
            sticks[i],
            trail=trail,
            scale=int(scale),
            arm_box=box,
            view=view,
        )
        for i, (tr, name) in enumerate(zip(traces, names, strict=True))
    ]
    canvas.draw()  # the static parts, once
    background = canvas.copy_from_bbox(fig.bbox)

    frames = list(range(0, steps, int(stride)))
    if frames[-1] != steps - 1:
        frames.append(steps - 1)
    out.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(frames), desc=f"animate {out.name}", unit="frame", file=sys.stderr, disable=not progress)
    try:
        with writer.saving(fig, str(out), dpi):
            for k in frames:
                canvas.restore_region(background)
                for r in rows:
                    r.update(k)
                    r.draw()
                writer.grab_frame()
                bar.update(1)
    finally:
        bar.close()
    return out
