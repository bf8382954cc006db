"""The README as a newcomer reads it: every Python block runs as written."""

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


def test_the_readme_has_python_blocks():
    assert len(python_blocks(README.read_text())) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(python_blocks(README.read_text()))))
def test_readme_python_block_runs(index, data_dir, tmp_path):
    """Each block alone, in a fresh interpreter, in a folder holding a copy of ``configs/``."""
    code = python_blocks(README.read_text())[index]
    shutil.copytree(REPO / "configs", tmp_path / "configs")
    env = {**os.environ, "MRSLAM_DATA": str(data_dir), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"README block {index + 1} failed:\n{code}\n{proc.stderr}"
