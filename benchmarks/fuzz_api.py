"""The long schemathesis run: many examples per operation (the test suite runs 8).

Run:  python benchmarks/fuzz_api.py [--examples 200]
Prints the number of generated cases and fails on any 5xx or non-conforming answer.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=200)
    args = parser.parse_args()
    env = {**os.environ, "VSL_FUZZ_EXAMPLES": str(args.examples)}
    return subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            str(ROOT / "tests/security/test_fuzz_schemathesis.py")],
                           env=env, cwd=ROOT)


if __name__ == "__main__":
    sys.exit(main())
