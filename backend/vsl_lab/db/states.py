"""The states of a queue item, in a module of their own: the command line's remote commands
and the registry name them without importing SQLAlchemy and the models (0.4 s of CPU)."""

QUEUE_STATES = ("queued", "running", "completed", "failed", "cancelled", "aborted", "interrupted")
FINISHED_STATES = ("completed", "failed", "cancelled", "aborted", "interrupted")
