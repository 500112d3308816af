"""An independent check of executed machine setpoints against the robot's joint limits."""
import numpy as np

from shared.config import RobotConfig
from shared.kinematics import axis_space
from shared.machine import from_machine

#: relative slack of each derived value, as the gate's: rounding for the velocity and the
#: acceleration, 1 % for the jerk (its stencil spans three cycles)
SLACK = {"velocity": 1e-6, "acceleration": 1e-6, "jerk": 1e-2}


def assert_within_limits(setpoints: np.ndarray, robot: RobotConfig) -> dict[str, float]:
    """Machine setpoints (M, 5), one per cycle: back to joints (``from_machine``), velocity,
    acceleration and jerk by finite differences at the cycle, each against the robot's limit
    (A5 on its coupled shaft, ``axis_space``) times 1 + :data:`SLACK`.  Returns the largest
    ratio to the limit per derivative."""
    q, _ = from_machine(np.asarray(setpoints, dtype=float), robot)
    assert np.isfinite(q).all()
    x = axis_space(q, robot)
    ratios = {}
    for order, name in enumerate(SLACK, 1):
        limit = np.array([getattr(a, name) for a in robot.axes])
        d = np.abs(np.diff(x, order, axis=0)) / robot.cycle ** order
        k, j = np.unravel_index(np.argmax(d / limit), d.shape)
        ratios[name] = float(d[k, j] / limit[j])
        assert ratios[name] <= 1 + SLACK[name], (
            f"{name} of A{j + 1} at cycle {k}: {d[k, j]:.6g}, {ratios[name]:.4f} of the limit")
    return ratios


def assert_smooth_hold(setpoints: np.ndarray, path: np.ndarray, hold_time: float,
                       robot: RobotConfig) -> float:
    """The jerk of executed setpoints (M, 5) through a feed hold of ``hold_time`` [s] on the
    machine path ``path`` (N, 5) stays within what a C2 hold can add to the path's own (the
    bound of services/plc_sim/feed_hold.py, per axis: the path's peak jerk + 3 |acc| 1.875 / T
    + |vel| 5.78 / T^2, all from finite differences of the path, and 1e-6 of the limit for
    rounding) plus 5 %: a stop that kinks
    the path (linear interpolation between samples) shows jerk spikes far above it.  Returns
    the largest ratio to that bound."""
    def derivs(m: np.ndarray) -> list[np.ndarray]:
        q, _ = from_machine(np.asarray(m, dtype=float), robot)
        x = axis_space(q, robot)
        return [np.abs(np.diff(x, r, axis=0)).max(axis=0) / robot.cycle ** r for r in (1, 2, 3)]
    v, a, j = derivs(path)
    floor = 1e-6 * np.array([ax.jerk for ax in robot.axes])     # rounding of an axis at rest
    bound = j + 3 * a * 1.875 / hold_time + v * 5.78 / hold_time ** 2 + floor
    got = derivs(setpoints)[2]
    ratio = float((got / bound).max())
    assert ratio <= 1.05, f"jerk through the hold at {ratio:.3f} of the C2 bound ({got} vs {bound})"
    return ratio
