"""``python -m shared.bus router ...``: the Zenoh router (:func:`shared.bus.router.main`)."""
import sys

from shared.bus.router import main

sys.exit(main())
