"""Fleet-manager adapters: the messages of openTCS and Open-RMF in, a `POST /v1/dispatch` state out, and
the answer back as the messages that give the free vehicle its task (docs/serve.md).

Pure functions over JSON-ready dicts; the HTTP or ROS 2 calls stay with the caller. Each schema named in
`opentcs` and `openrmf` is the one read in the fleet manager's own repository; copies of them, with their
licences and upstream commits, are in tests/specs/, and tests/test_adapters.py validates every message
read or written here against them.

What neither message carries, the adapter keeps: which slot each other vehicle is heading to (its
`destinations`), as the slot of the order it was last given until that order finished.
"""
from .openrmf import (API_ACKNOWLEDGE, API_RESPONDING, ROBOT_READY, api_request, from_open_rmf,
                      read_api_response, rmf_slot, to_open_rmf, waypoints_of)
from .opentcs import MM, from_opentcs, opentcs_assignment, opentcs_slot, to_opentcs

__all__ = ["API_ACKNOWLEDGE", "API_RESPONDING", "MM", "ROBOT_READY", "api_request", "from_open_rmf",
           "from_opentcs", "opentcs_assignment", "opentcs_slot", "read_api_response", "rmf_slot",
           "to_open_rmf", "to_opentcs", "waypoints_of"]
