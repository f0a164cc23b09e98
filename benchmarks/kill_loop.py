"""Kill a real server hard (SIGKILL) at random points of runs, many times; check every restart.

Run:  python benchmarks/kill_loop.py [--kills 50] [--seed 7]
After each restart: no finished run missing or altered, the interrupted run readable, the
queue's order unchanged, PRAGMA integrity_check ok. Prints the count of kills survived.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.reliability.test_kill_loop import kill_loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        survived = kill_loop(Path(tmp), args.kills, args.seed)
    print(f"kills survived: {survived} of {args.kills} (seed {args.seed}, "
          f"{time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
