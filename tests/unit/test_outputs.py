"""Result folders: checked before a run starts; a failed write is one clear line."""

from __future__ import annotations

import errno
import os

import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import MrSlamError, OutputError
from mrslam.io.folders import check_writable
from mrslam.io.results import write_json

runner = CliRunner()


def test_check_writable_creates_and_probes(tmp_path):
    out = check_writable(tmp_path / "a" / "b")
    assert out.is_dir() and list(out.iterdir()) == []  # the probe file is gone
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        check_writable(f)


def test_an_unwritable_folder_is_refused(tmp_path, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(tempfile, "mkstemp", denied)  # root ignores chmod; fake the refusal
    with pytest.raises(OutputError, match=r"not writable \(Permission denied"):
        check_writable(tmp_path / "ro")


def test_a_full_disk_is_one_line(tmp_path, monkeypatch):
    real_fdopen = os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fdopen", lambda fd, mode="r": Full(real_fdopen(fd, mode)))
    with pytest.raises(OutputError) as ei:
        write_json(tmp_path / "m.json", {"a": 1})
    assert "No space left on device" in str(ei.value) and "\n" not in str(ei.value)
    assert isinstance(ei.value, MrSlamError) and isinstance(ei.value, OSError)
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind


@pytest.mark.parametrize("command", ["simulate", "run", "leader"])
def test_out_that_is_a_file_fails_before_any_work(configs_dir, tmp_path, command, monkeypatch):
    monkeypatch.setenv("MRSLAM_TEAM_KEY", "a-team-key-for-the-cli-test-0123")
    f = tmp_path / "taken"
    f.write_text("x")
    res = runner.invoke(app, [command, str(configs_dir / "two_robots.toml"), "--out", str(f)])
    assert res.exit_code == 1
    assert "exists and is not a folder" in res.output
    assert "Traceback" not in res.output and f.read_text() == "x"
