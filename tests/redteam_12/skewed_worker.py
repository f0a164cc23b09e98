"""``vsl-lab`` with this process's wall clock off by ``VSL_TEST_CLOCK_SKEW_S`` seconds (as on
a host whose clock drifted): ``python -m tests.redteam_12.skewed_worker worker --rig sim``."""

from __future__ import annotations

import os
import sys
from datetime import datetime, timedelta

import vsl_lab.db.models as models
from vsl_lab.services import leases

SKEW = timedelta(seconds=float(os.environ.get("VSL_TEST_CLOCK_SKEW_S", "0")))
_real = models.utcnow


def skewed_utcnow() -> datetime:
    return _real() + SKEW


models.utcnow = skewed_utcnow
leases.utcnow = skewed_utcnow  # imported by name

if __name__ == "__main__":
    from vsl_lab.cli import main

    sys.exit(main(sys.argv[1:]))
