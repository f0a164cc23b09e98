"""The viser 3D viewer's server, started in the lab process (its scene is built in a later issue).

It binds to 127.0.0.1 unless configured, and offers no control of the rig: it is a display.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vsl_lab.lab import Lab

log = logging.getLogger(__name__)


def start_viewer(lab: Lab) -> Any:
    """Start viser on the configured host and port; returns the server (or None on failure)."""
    try:
        import viser

        server = viser.ViserServer(host=lab.settings.viewer_host, port=lab.settings.viewer_port,
                                   label="VSL Lab", verbose=False)
    except Exception:  # the API must come up even if the viewer cannot
        log.exception("the 3D viewer could not start")
        return None
    server.scene.add_frame("/rig", show_axes=False)
    log.info("3D viewer on http://%s:%d", lab.settings.viewer_host, server.get_port())
    return server
