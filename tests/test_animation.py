"""qpservo.animation: a short run is animated as a small, valid GIF; the frames show the right poses."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from qpservo.animation import animate_run, frame_camera_poses, stick_figure
from qpservo.camera import Camera
from qpservo.errors import RangeError, ShapeError
from qpservo.models import pa10, pa10_camera
from qpservo.robot import Robot
from qpservo.sequences import load_sequence, marker_points
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse
from qpservo.trace import Trace

STEPS = 6


@pytest.fixture(scope="module")
def models() -> tuple[Robot, Camera]:
    return pa10(), pa10_camera()


@pytest.fixture(scope="module")
def runs(models: tuple[Robot, Camera]) -> list[Trace]:
    robot, camera = models
    kw = {"dt": 0.01, "max_steps": STEPS}
    return [
        simulate(robot, camera, "medium", 3, solver=PseudoInverse("scale"), **kw),
        simulate(robot, camera, "medium", 3, solver=QP("daqp"), **kw),
    ]


def test_animate_run_writes_a_small_gif(
    runs: list[Trace], models: tuple[Robot, Camera], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    robot, camera = models
    out = animate_run(runs, robot, camera, path=tmp_path / "sub" / "run.gif", labels=["baseline", "QP"])
    assert out == tmp_path / "sub" / "run.gif"
    data = out.read_bytes()
    assert data[:6] in (b"GIF87a", b"GIF89a")
    assert out.stat().st_size < 300_000
    with Image.open(out) as im:
        assert im.n_frames == STEPS
        assert im.size == (680, 593)  # 8.5 in at 80 dpi, two rows
        im.seek(STEPS - 1)
        frame = np.asarray(im.convert("RGB"))
    # The rendered marker (Marker1's red circle) is in the frame.
    red = (frame[:, :, 0] > 200) & (frame[:, :, 1] < 60) & (frame[:, :, 2] < 60)
    assert red.sum() > 50
    assert "animate run.gif" in capsys.readouterr().err  # the progress bar, on stderr


def test_animate_run_options(runs: list[Trace], models: tuple[Robot, Camera], tmp_path: Path) -> None:
    robot, camera = models
    poses = load_sequence("medium")
    out = animate_run(
        runs[1], robot, camera, poses, path=tmp_path / "qp.gif", stride=4, trail=2, progress=False, dpi=50
    )
    with Image.open(out) as im:
        assert im.n_frames == 3  # steps 0 and 4, and the last step
        assert im.size[0] == 425
    with pytest.raises(RangeError, match=r"\.gif"):
        animate_run(runs[1], robot, camera, path=tmp_path / "run.png", progress=False)
    with pytest.raises(RangeError):
        animate_run(runs[1], robot, camera, path=tmp_path / "run.gif", stride=0, progress=False)
    with pytest.raises(ShapeError):
        animate_run(runs[1], robot, camera, poses[:3], path=tmp_path / "run.gif", progress=False)
    with pytest.raises(ShapeError):
        animate_run(runs, robot, camera, path=tmp_path / "run.gif", labels=["one"], progress=False)
    with pytest.raises(ShapeError):
        animate_run([], robot, camera, path=tmp_path / "run.gif", progress=False)
    with pytest.raises(RangeError):
        animate_run(runs[1], robot, Camera.normalized(), path=tmp_path / "run.gif", progress=False)


def test_frames_show_the_measured_poses(runs: list[Trace], models: tuple[Robot, Camera]) -> None:
    """Frame k: camera where step k − 1 left the robot, marker at pose k; projecting gives trace.pixels[k]."""
    robot, camera = models
    tr = runs[0]
    T = frame_camera_poses(tr, robot)
    assert T.shape == (STEPS, 4, 4)
    assert np.allclose(T[0], robot.camera_pose(tr.q0))
    poses = load_sequence("medium")
    pts = marker_points(3)
    for k in range(STEPS):
        world = pts @ poses[k][:3, :3].T + poses[k][:3, 3]
        local = (world - T[k][:3, 3]) @ T[k][:3, :3]
        uv, _ = camera.project(local)
        assert np.allclose(uv, tr.pixels[k], atol=1e-9)
    stick = stick_figure(robot, tr.q0)
    assert stick.shape == (robot.model.njoints + 1, 3)
    assert np.allclose(stick[0], 0.0) and np.allclose(stick[-1], T[0][:3, 3])


def test_mp4_needs_ffmpeg(runs: list[Trace], models: tuple[Robot, Camera], tmp_path: Path) -> None:
    from matplotlib import animation

    robot, camera = models
    if animation.writers.is_available("ffmpeg"):
        out = animate_run(runs[1], robot, camera, path=tmp_path / "run.mp4", progress=False)
        assert out.stat().st_size > 0
    else:
        with pytest.raises(RangeError, match="ffmpeg"):
            animate_run(runs[1], robot, camera, path=tmp_path / "run.mp4", progress=False)


def test_benchmark_command_writes_a_gif(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "bench.gif"
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.animate", "--controller", "qp-daqp", "--max-steps", "3", "--out", str(out)],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
        env={"MPLBACKEND": "Agg", "PATH": "", "PYTHONPATH": str(root)},
    )
    assert f"wrote {out}" in proc.stdout
    assert "animate bench.gif" in proc.stderr
    with Image.open(out) as im:
        assert im.n_frames == 3


def test_animation_stays_lazy() -> None:
    code = (
        "import sys, qpservo\n"
        "assert 'qpservo.animation' not in sys.modules and 'matplotlib' not in sys.modules\n"
        "import qpservo.animation\n"
        "assert 'cv2' not in sys.modules and 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
