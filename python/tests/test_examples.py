"""The gallery runs headless and writes its figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(
    ("script", "figure"),
    [
        ("plan_collision.py", "collision-top-view.png"),
        ("fly_wing_rock.py", "wing-rock-flight.png"),
        ("smid_box.py", "smid-box.png"),
    ],
)
def test_an_example_runs_and_writes_its_figure(script: str, figure: str, tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    png = tmp_path / figure
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000


def test_the_readme_example_runs() -> None:
    root = EXAMPLES.parents[1]
    readme = (root / "README.md").read_text()
    section = readme.split("## From Python", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    run = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "'kind': 'solved'" in run.stdout
