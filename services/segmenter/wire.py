"""Messages <-> core objects of the segmenter (thin adapter; no Zenoh here)."""
from __future__ import annotations

from shared.plan_messages import Segments
from shared.segments import SegmentPlan


def segments_message(plan: SegmentPlan) -> Segments:
    return Segments(plan=plan.to_dict())


def segments_from_message(msg: Segments) -> SegmentPlan:
    return SegmentPlan.from_dict(msg.plan)
