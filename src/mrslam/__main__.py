"""``python -m mrslam``: the command line (:mod:`mrslam.cli`)."""

from mrslam.cli import app

app(prog_name="mrslam")
