"""One pipeline for every queued item, whichever executor runs it.

:mod:`~.policy` holds the frozen safety settings (:class:`SafetyPolicy`), :mod:`~.context` what
one item needs to run (:class:`RunContext`) and what a job handler may use
(:class:`JobContext`), :mod:`~.pipeline` the steps (validate → interlock → execute → seal) that
the rig's handler (``services.rig_runs``) and the cluster's task (``services.compute``) both run,
and :mod:`~.ports` what the Dask executor uses of a worker (so neither imports the other).
"""

from vsl_lab.services.execution.context import JobContext, RunContext
from vsl_lab.services.execution.pipeline import Cleared, Refused, interlock, run_item, validate
from vsl_lab.services.execution.policy import SafetyPolicy

__all__ = ["Cleared", "JobContext", "Refused", "RunContext", "SafetyPolicy", "interlock",
           "run_item", "validate"]
