"""Messages <-> core objects of the segmenter (thin adapter; no Zenoh here)."""
from __future__ import annotations

from dataclasses import asdict

from shared.plan_messages import PlanRequest, PointRecord, Segments, SettingsRecord
from shared.segments import SegmentPlan
from shared.settings import PlanSettings

from services.segmenter.points import Point, PointTable, check_values


def request_message(points: PointTable, settings: PlanSettings) -> PlanRequest:
    return PlanRequest(points=[PointRecord(**asdict(p)) for p in points.points],
                       settings=SettingsRecord(**settings.to_dict()), points_file=points.source)


def request_from_message(msg: PlanRequest) -> tuple[PointTable, PlanSettings]:
    pts = tuple(Point(**{k: getattr(r, k) for k in Point.__dataclass_fields__}) for r in msg.points)
    s = msg.settings
    points = check_values(PointTable(pts, msg.points_file))  # the file's cell rules: finite, signs
    return points, PlanSettings(v_max=s.v_max, a_max=s.a_max, j_max=s.j_max, cycle=s.cycle,
                                fastest=s.fastest, strict=s.strict, path_limits=s.path_limits)


def segments_message(plan: SegmentPlan) -> Segments:
    return Segments(plan=plan.to_dict())


def segments_from_message(msg: Segments) -> SegmentPlan:
    return SegmentPlan.from_dict(msg.plan)
