"""The 3D view (viser): the arm, the dummy head, live and replay; a display that moves nothing.

The package's interface is what this module exports: :func:`start_viewer` (given the process's
settings, session factory and event bus, a :class:`ViewerHost`), the :class:`Viewer` it
returns, the bounds the API checks, and :func:`replay_stream` (the pushed timeline). The rest
are its parts, one job each:

- :mod:`~vsl_lab.viewer.server`: the viser server, the shared scene, routing of replay commands
  to the browsers a caller may move.
- :mod:`~vsl_lab.viewer.client_view`: one browser's connection (sign-in, its scene, controls).
- :mod:`~vsl_lab.viewer.scene`: the arm and head drawn from the PRBM geometry.
- :mod:`~vsl_lab.viewer.head`: the dummy head's geometry and the contact arrow.
- :mod:`~vsl_lab.viewer.replay`: a stored run's replay clock.
- :mod:`~vsl_lab.viewer.timeline`: the change counter and the stream that pushes the views'
  replay states to the dashboard.
"""

from vsl_lab.viewer.client_view import ClientView
from vsl_lab.viewer.replay import SPEED_MAX, SPEED_MIN, Replay
from vsl_lab.viewer.scene import ArmScene, stiffness_color
from vsl_lab.viewer.server import PENDING_S, URL_TICKET, Viewer, ViewerHost, start_viewer
from vsl_lab.viewer.timeline import replay_stream

__all__ = [
    "PENDING_S",
    "SPEED_MAX",
    "SPEED_MIN",
    "URL_TICKET",
    "ArmScene",
    "ClientView",
    "Replay",
    "Viewer",
    "ViewerHost",
    "replay_stream",
    "start_viewer",
    "stiffness_color",
]
