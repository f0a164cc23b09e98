"""``vsl-lab`` that has done its imports and then waits for the file ``VSL_TEST_START_GATE`` to
exist before it runs (a worker that a supervisor starts at a chosen moment, without the
seconds of imports of a loaded machine): ``python -m tests.redteam_12.gated_worker worker``."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import vsl_lab.lab  # noqa: F401 - the slow imports, before the gate
from vsl_lab.cli import main

if __name__ == "__main__":
    gate = Path(os.environ["VSL_TEST_START_GATE"])
    print("gated: waiting for the gate", flush=True)
    while not gate.exists():
        time.sleep(0.005)
    sys.exit(main(sys.argv[1:]))
