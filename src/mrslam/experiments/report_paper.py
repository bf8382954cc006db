"""The paper's reported figures (the project's NOTES.md, "Reported figures") and the report's
names for the methods, map choices and noise readings."""

from __future__ import annotations

from typing import Any

LABELS = {"data_association": "data association", "inter_robot": "inter-robot observation",
          "selector": "selector (Fig. 3)", "fused": "fused estimate",
          "data_association_unrefined": "data association, refinement off (the paper's)",
          "data_association_refined": "data association, refinement on (beyond the paper)"}
#: Fig. 2's readings: sensor whose range noise is swept -> (heading, description)
NOISE_READINGS: dict[str, tuple[str, str]] = {
    "landmark": ("Fig. 2a", "landmark-sensor range noise only"),
    "inter_robot": ("Fig. 2b", "inter-robot-sensor range noise only"),
    "both": ("Fig. 2c", "both sensors' range noise"),
}
MAP_POSES = {"max_weight": "the maximum-weight particle's pose",
             "weighted": "the weighted mean pose (eq. 14-15 applied to the pose)",
             "moment_matched": "the weighted mean pose, mixture covariance"}
MAP_LABELS = {"max_weight": "maximum weight", "weighted": "combination (eq. 14-15)",
              "moment_matched": "moment-matched combination"}

#: NOTES.md, "Reported figures"
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float, float]] = {
    ("inter_robot", "max_weight"): (4.7347, 5.6185, 0.1096),
    ("inter_robot", "weighted"): (4.015, 4.9955, 0.1105),
    ("data_association", "max_weight"): (0.3309, 0.4887, 0.0),
    ("data_association", "weighted"): (0.3938, 0.3386, 0.0),
}
PAPER_TABLE2: dict[tuple[str, str], tuple[float, float, float]] = {
    ("data_association", "little"): (100.0, 100.0, 100.0),
    ("data_association", "large"): (7.303, 0.76, 0.0),
    ("inter_robot", "little"): (0.953, 4.492, 0.39),
    ("inter_robot", "large"): (7.58, 3.3403, 1.84),
}
PAPER_TABLE3: dict[tuple[str, str], tuple[float, float]] = {
    ("data_association", "dx"): (0.5635, 0.0202),
    ("data_association", "dy"): (0.1698, 0.0497),
    ("data_association", "landmark_x"): (0.36515, 0.0500),
    ("data_association", "landmark_y"): (0.15465, 0.0662),
    ("inter_robot", "dx"): (8.0398, 8.2956),
    ("inter_robot", "dy"): (0.97155, 0.8102),
    ("inter_robot", "landmark_x"): (2.83225, 2.81375),
    ("inter_robot", "landmark_y"): (1.74885, 1.50365),
}
PAPER_MISSIONS: dict[str, list[dict[str, Any]]] = {
    "two_robots": [
        {"follower": 2, "overlap": 2, "method": "inter_robot",
         "T": (39.0889, -39.4249, -0.0013)},
        {"follower": 2, "overlap": 13, "method": "data_association",
         "T": (41.1119, -39.2071, 0.0)},
    ],
    "four_robots": [
        {"follower": 2, "overlap": 14, "method": "data_association", "T": None},
        {"follower": 3, "overlap": 5, "method": "inter_robot", "T": (36.8141, 41.6536, 0.1100)},
        {"follower": 4, "overlap": 19, "method": "data_association",
         "T": (40.7603, -40.4778, 0.0)},
    ],
}
PAPER_THRESHOLD = 10

#: the order of Fig. 2's readings in the report
NOISE_SENSORS_ORDER = ("landmark", "inter_robot", "both")
