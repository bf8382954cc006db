"""README blocks that show what the program prints are checked against what it prints."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"


def python_blocks(text: str) -> list[str]:
    """The bodies of the README's ```python fenced blocks, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def _env(data_dir: Path | None = None) -> dict[str, str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(REPO / "src")}
    if data_dir is not None:
        env["MRSLAM_DATA"] = str(data_dir)
    return env


def test_the_error_example_is_what_the_program_prints(tmp_path: Path) -> None:
    text = README.read_text()
    m = re.search(r"^\$ mrslam simulate bad\.toml\n(.*)$", text, flags=re.M)
    assert m is not None, "the README's error example is gone"
    shown = m.group(1)
    # the README says what bad.toml is: configs/two_robots.toml with sigma_range_m = -1.0
    # under [sensor]
    assert "`sigma_range_m = -1.0` under `[sensor]`" in text
    cfg = (REPO / "configs" / "two_robots.toml").read_text()
    assert "[sensor]\n" in cfg
    bad = cfg.replace("[sensor]\n", "[sensor]\nsigma_range_m = -1.0\n", 1)
    (tmp_path / "bad.toml").write_text(bad)
    proc = subprocess.run([sys.executable, "-m", "mrslam", "simulate", "bad.toml"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert (proc.stdout + proc.stderr).strip() == shown.strip()


def _align_block() -> str:
    return next(b for b in python_blocks(README.read_text()) if "align_maps(" in b)


def test_the_align_maps_example_uses_the_missions_settings() -> None:
    block = _align_block()
    assert "selection_config(scenario.config)" in block
    assert "print(sel.overlap, rv.overlap" in block


@pytest.mark.slow
def test_the_align_maps_example_counts_the_missions_overlap(data_dir: Path,
                                                            tmp_path: Path) -> None:
    """The block's align_maps call counts the overlap the mission printed for that rendezvous."""
    shutil.copytree(REPO / "configs", tmp_path / "configs")
    code = _align_block() + "\nassert sel.overlap == rv.overlap, (sel.overlap, rv.overlap)\n"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(data_dir),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
