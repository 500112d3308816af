"""``python -m services.timescaler [--endpoint E] [--robot FILE] [--shard k/n]``"""
import sys

from shared.plan_messages import Segments
from shared.service import main

from services.timescaler.service import INPUT, NAME, OUTPUT, handle, is_large
from services.timescaler.stream_service import attach

sys.exit(main(sys.argv[1:], name=NAME, input_kind=INPUT, output_kind=OUTPUT, handler=handle,
              is_large=is_large, attach=attach,
              input_types=[Segments]))
