"""Messages <-> core objects of the kinematics stage (thin adapter; no Zenoh here)."""
from __future__ import annotations

import numpy as np

from shared.codec import DecodeError
from shared.joint_trajectory import JointTrajectory
from shared.plan_messages import Joint
from shared.plan_messages import Report as ReportMessage
from shared.report import Report

_ARRAYS = ("t", "segment", "q", "dq", "ddq", "dddq", "m", "dm", "e")


def joint_message(joint: JointTrajectory) -> Joint:
    return Joint(**{k: getattr(joint, k) for k in _ARRAYS})


def joint_from_message(msg: Joint) -> JointTrajectory:
    """The joint trajectory of a Joint message; DecodeError when an array holds NaN or inf."""
    arrays = {k: np.asarray(getattr(msg, k)) for k in _ARRAYS}
    for k, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise DecodeError(k, "holds NaN or inf")
    return JointTrajectory(**arrays)


def report_message(report: Report) -> ReportMessage:
    return ReportMessage(report=report.to_dict())


def report_from_message(msg: ReportMessage) -> Report:
    return Report.from_dict(msg.report)
