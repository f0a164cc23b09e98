"""The ``vsl-lab`` command line (``vsl_lab.cli:main``, ``python -m vsl_lab.cli``).

- :mod:`~vsl_lab.cli.commands`: the parser, ``main``, and the commands that run in this
  process: serve, api, worker, db upgrade/backup/restore, token create.
- :mod:`~vsl_lab.cli.remote`: the commands that talk to a running server through
  :class:`vsl_lab.client.LabClient`: submit, sweep, queue, runs, export.
- :mod:`~vsl_lab.cli.calibrate`: calibrate and calibrations.
- :mod:`~vsl_lab.cli.campaign`: campaign create, list, show, pause, resume, cancel.
"""

from vsl_lab.cli.commands import DEFAULT_COLUMNS, main, parser, run_columns

__all__ = ["DEFAULT_COLUMNS", "main", "parser", "run_columns"]
