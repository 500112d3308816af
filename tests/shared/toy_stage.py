"""A toy stage for the tests of shared.service: ``ToyRequest(x)`` -> ``ToyAnswer(y=2x)``.

Run as a process: ``python tests/shared/toy_stage.py --endpoint E [--shard k/n]``.  The request
can ask for a failure (``fail="point"`` raises a PointError, ``"crash"`` a RuntimeError) or a
delay (seconds) before answering.
"""
from __future__ import annotations

import os
import sys
import time

if __name__ == "__main__":  # run as a script: make the repository importable
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from shared.envelope import Message, message
from shared.errors import PointError
from shared.registry import register
from shared.schema import Array
from shared.service import main


@register
@message("ToyRequest", 1)
class ToyRequest(Message):
    x: float
    delay: float = 0.0
    fail: str = ""


@register
@message("ToyAnswer", 1)
class ToyAnswer(Message):
    y: float
    pid: int
    values: Array("<f8", ("N",))


def handle(msg: ToyRequest, robot) -> ToyAnswer:
    if msg.delay:
        time.sleep(msg.delay)
    if msg.fail == "point":
        raise PointError("P3", "too close to P2", field="x", value=msg.x)
    if msg.fail == "crash":
        raise RuntimeError("boom")
    return ToyAnswer(y=2 * msg.x, pid=os.getpid(), values=[msg.x] * 3)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], name="toy", input_kind="request", output_kind="segments",
                  handler=handle, input_types=[ToyRequest]))
