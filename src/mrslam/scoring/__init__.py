"""Scoring apart from running: estimates against the truth a source has.

Running a mission never needs the truth; these functions compare its maps, trajectories and
transforms with whatever truth there is, in the estimate's own frame and after an SE(2) fit.
"""

from mrslam.scoring.score import score

__all__ = ["score"]
