"""Generate the documentation's figures: the tutorial's, the home page's, the detection overlay and the animations.

    python docs/make_figures.py                          # everything (about a minute)
    python docs/make_figures.py --only detection   # one group: tutorial, home, detection, cases, animations

* ``tutorial``: what the tutorial's own code blocks save. The script runs the ```python blocks of
  docs/tutorial.md in order in a temporary directory and copies the PNGs they write to
  docs/figures/tutorial/, so a figure on the page is always the one its code makes.
* ``home``: docs/figures/tutorial/error_medium_10ms.png, the home page's error over time (medium
  sequence, 3 points, ΔT = 10 ms: baseline against QP).
* ``detection``: docs/figures/vision/detection_marker_color_01.png, `qpservo.vision.detect_marker1`
  on a real photo (tests/data/photos/marker_color/marker_color_01.png) drawn by
  `qpservo.plotting.plot_detection`: the found centres and their order.
* ``cases``: docs/figures/cases/panda_image_paths.png, the Standard cases page's Panda run with a
  cautious 0.5 rad/s velocity limit, drawn by `qpservo.plotting.plot_image_paths` (the image border,
  the targets, baseline and QP), ΔT = 20 ms.
* ``animations``: docs/figures/animations/*.gif, `python -m benchmarks.animate` of the baseline
  against the QP where the baseline loses the marker (medium at ΔT = 10 ms, fast at 20 ms).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from qpservo.models import pa10, pa10_camera
from qpservo.plotting import plot_detection, plot_error, plot_image_paths
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
OUT = DOCS / "figures" / "tutorial"
VISION_OUT = DOCS / "figures" / "vision"
CASES_OUT = DOCS / "figures" / "cases"
ANIMATION_OUT = DOCS / "figures" / "animations"
PHOTO = ROOT / "tests" / "data" / "photos" / "marker_color" / "marker_color_01.png"
PYTHON_BLOCK = re.compile(r"^```python[^\n]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
#: The animations: file name -> arguments of ``python -m benchmarks.animate``.
ANIMATIONS = {
    "medium_3pt_10ms.gif": ["--sequence", "medium", "--dt", "0.010"],
    "fast_3pt_20ms.gif": ["--sequence", "fast", "--dt", "0.020"],
}


def tutorial_figures() -> list[Path]:
    """Run the tutorial's code blocks; copy the PNGs they save."""
    OUT.mkdir(parents=True, exist_ok=True)
    blocks = PYTHON_BLOCK.findall((DOCS / "tutorial.md").read_text(encoding="utf-8"))
    here = Path.cwd()
    with tempfile.TemporaryDirectory() as tmp, redirect_stdout(StringIO()):
        os.chdir(tmp)
        try:
            namespace: dict[str, object] = {"__name__": "tutorial"}
            for code in blocks:
                exec(code, namespace)
        finally:
            os.chdir(here)
            plt.close("all")
        return [Path(shutil.copy(png, OUT / png.name)) for png in sorted(Path(tmp).glob("*.png"))]


def home_figure() -> list[Path]:
    """Pixel error over time, medium sequence, 3 points, ΔT = 10 ms: baseline against QP."""
    OUT.mkdir(parents=True, exist_ok=True)
    robot, camera = pa10(), pa10_camera()
    traces = [simulate(robot, camera, "medium", 3, solver=s, dt=0.01) for s in (PseudoInverse(), QP())]
    labels = ["2016 baseline (pseudo-inverse, scaled)", "QP (qpservo)"]
    path = OUT / "error_medium_10ms.png"
    fig = plot_error(traces, labels, title="Medium sequence, 3 points, ΔT = 10 ms, τ = 0 ms", path=path)
    plt.close(fig)
    return [path]


def detection_figure() -> list[Path]:
    """The Marker1 detector on a real photo: the found centres, numbered in their order."""
    import cv2

    from qpservo.vision import detect_marker1

    image = cv2.imread(str(PHOTO))
    if image is None:
        raise FileNotFoundError(PHOTO)
    detection = detect_marker1(image)
    path = VISION_OUT / f"detection_{PHOTO.stem}.png"
    fig = plot_detection(
        image,
        detection,
        title=f"detect_marker1 on {PHOTO.name}: centres [px], 1 = red, clockwise",
        path=path,
    )
    plt.close(fig)
    # A photo does not compress as a PNG of full colour: 128 colours keep it at about 120 KB.
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)
    return [path]


def cases_figure() -> list[Path]:
    """The Panda's figure-eight in the image plane at 0.5 rad/s: the 2016 baseline against the QP."""
    from importlib.resources import as_file, files

    import numpy as np

    from qpservo.models import PANDA_HOME, PANDA_MARKER_START, panda_camera, panda_marker_poses
    from qpservo.robot import Robot

    with as_file(files("qpservo") / "data" / "panda.urdf") as urdf:
        robot = Robot.from_urdf(urdf, camera_frame="camera", home=PANDA_HOME, velocity_limits=np.full(7, 0.5))
    camera = panda_camera()
    traces = [
        simulate(robot, camera, panda_marker_poses(), 3, solver=s, dt=0.02, marker_start=PANDA_MARKER_START)
        for s in (PseudoInverse(), QP("daqp"))
    ]
    path = CASES_OUT / "panda_image_paths.png"
    fig = plot_image_paths(
        traces,
        width=camera.width,
        height=camera.height,
        labels=[
            f"2016 baseline (pinv-scale), max {traces[0].summary()['max_error_after_start_px']:.0f} px",
            f"QP (qp-daqp), max {traces[1].summary()['max_error_after_start_px']:.0f} px",
        ],
        title="Image-plane paths [px]: Panda figure-eight, 3 points, ΔT = 20 ms, v_max = 0.5 rad/s",
        path=path,
    )
    plt.close(fig)
    return [path]


def animations() -> list[Path]:
    """The baseline against the QP, as GIFs (``python -m benchmarks.animate``)."""
    ANIMATION_OUT.mkdir(parents=True, exist_ok=True)
    written = []
    for name, args in ANIMATIONS.items():
        out = ANIMATION_OUT / name
        command = [sys.executable, "-m", "benchmarks.animate", *args, "--controller", "pinv-scale,qp-daqp"]
        subprocess.run([*command, "--out", str(out)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        written.append(out)
    return written


GROUPS: dict[str, Callable[[], list[Path]]] = {
    "tutorial": tutorial_figures,
    "home": home_figure,
    "detection": detection_figure,
    "cases": cases_figure,
    "animations": animations,
}


def main(argv: Sequence[str] | None = None) -> None:
    """Write the figures of the groups asked for (default all)."""
    parser = argparse.ArgumentParser(prog="python docs/make_figures.py", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only",
        default=",".join(GROUPS),
        help=f"comma list of figure groups: {', '.join(GROUPS)} (default all)",
    )
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in GROUPS]
    if unknown:
        parser.error(f"unknown groups {unknown}; choose from {', '.join(GROUPS)}")
    for name in names:
        for path in GROUPS[name]():
            print(f"wrote {path.relative_to(ROOT)} ({path.stat().st_size / 1000:.0f} KB)")  # noqa: T201


if __name__ == "__main__":
    main()
