"""``python -m services.segmenter [--endpoint E] [--robot FILE] [--shard k/n]``"""
import sys

from shared.plan_messages import PlanRequest
from shared.service import main

from services.segmenter.service import INPUT, NAME, OUTPUT, handle, is_large

sys.exit(main(sys.argv[1:], name=NAME, input_kind=INPUT, output_kind=OUTPUT, handler=handle,
              is_large=is_large,
              input_types=[PlanRequest]))
