"""Generate the documentation's figures into docs/figures/tutorial/.

    python docs/make_figures.py

The tutorial's figures are what its own code blocks save: the script runs the ```python blocks of
docs/tutorial.md in order in a temporary directory and copies the PNGs they write, so a figure on the
page is always the one its code makes. The home page's figure (medium sequence) is drawn here.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from qpservo.models import pa10, pa10_camera
from qpservo.plotting import plot_error
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse

DOCS = Path(__file__).resolve().parent
OUT = DOCS / "figures" / "tutorial"
PYTHON_BLOCK = re.compile(r"^```python[^\n]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def tutorial_figures() -> list[Path]:
    """Run the tutorial's code blocks; copy the PNGs they save."""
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


def home_figure() -> Path:
    """Pixel error over time, medium sequence, 3 points, ΔT = 10 ms: baseline against QP."""
    robot, camera = pa10(), pa10_camera()
    traces = [simulate(robot, camera, "medium", 3, solver=s, dt=0.01) for s in (PseudoInverse(), QP())]
    labels = ["2016 baseline (pseudo-inverse, scaled)", "QP (qpservo)"]
    path = OUT / "error_medium_10ms.png"
    fig = plot_error(traces, labels, title="Medium sequence, 3 points, ΔT = 10 ms", path=path)
    plt.close(fig)
    return path


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for path in [*tutorial_figures(), home_figure()]:
        print(f"wrote {path.relative_to(DOCS.parent)} ({path.stat().st_size / 1000:.0f} KB)")  # noqa: T201


if __name__ == "__main__":
    main()
