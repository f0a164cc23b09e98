"""``python -m vsl_lab.cli``: the ``vsl-lab`` command."""

import sys

from vsl_lab.cli import main

sys.exit(main())
