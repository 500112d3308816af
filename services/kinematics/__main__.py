"""``python -m services.kinematics [--endpoint E] [--robot FILE] [--shard k/n]``"""
import sys

from shared.plan_messages import Task
from shared.service import main
from shared.stream_messages import TaskWindow

from services.kinematics.service import ALSO, INPUT, NAME, OUTPUT, handle, is_large

sys.exit(main(sys.argv[1:], name=NAME, input_kind=INPUT, output_kind=OUTPUT, handler=handle,
              is_large=is_large, large_bytes=None, also=ALSO,
              input_types=[Task, TaskWindow]))
