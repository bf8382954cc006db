"""Motion models (bottom layer: NumPy, :mod:`mrslam.geometry` and :mod:`mrslam.errors` only).

``motion_model(name, ...)`` for ``name`` in :func:`available_motion_models`:

- ``"bicycle"``: Bailey's kinematic steering model, controls (speed, steering angle), with a
  wheelbase (:mod:`mrslam.motion.bicycle`);
- ``"unicycle"``: odometry (forward and angular velocity) driven as exact arcs
  (:mod:`mrslam.motion.unicycle`);
- ``"ackermann"``: the Victoria Park car, controls (rear-left encoder speed, steering angle),
  moving its laser's pose (:mod:`mrslam.motion.ackermann`).

Each provides what :class:`~mrslam.motion.base.MotionModel` names: the model ``f``, its
Jacobians ``F_x`` and ``F_u``, and ``increment`` (a run of control samples composed into one
increment in the robot's frame with its covariance).
"""

from mrslam.motion.ackermann import AckermannModel, ackermann_increment
from mrslam.motion.base import (
    MOTION_MODELS,
    MotionModel,
    available_motion_models,
    motion_model,
    register_motion_model,
)
from mrslam.motion.bicycle import BicycleModel, bicycle_increment
from mrslam.motion.unicycle import UnicycleModel, unicycle_increment

register_motion_model("ackermann", AckermannModel)
register_motion_model("bicycle", BicycleModel)
register_motion_model("unicycle", UnicycleModel)

__all__ = [
    "MOTION_MODELS",
    "AckermannModel",
    "BicycleModel",
    "MotionModel",
    "UnicycleModel",
    "ackermann_increment",
    "available_motion_models",
    "bicycle_increment",
    "motion_model",
    "register_motion_model",
    "unicycle_increment",
]
