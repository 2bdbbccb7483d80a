"""Fleet-manager adapters: the messages of openTCS and Open-RMF in, a `POST /v1/dispatch` state out, and
the answer back as the messages that give the free vehicle its task or send it to charge (docs/serve.md);
and the fleet call's (POST /v1/assign: `opentcs_fleet`, with withdrawals and re-dispatches; `openrmf_fleet`, with
cancellations and re-requests).

Pure functions over JSON-ready dicts; the HTTP or ROS 2 calls stay with the caller. Each schema named in
`opentcs`, `opentcs_orders`, `openrmf` and `openrmf_orders` is the one read in the fleet manager's own
repository; copies of them, with their licences and upstream commits, are in tests/specs/, and
tests/test_adapters.py validates every message read or written here against them.

What neither message carries, the adapter keeps: which slot each other vehicle is heading to (its
`destinations`), as the slot of the order it was last given until that order finished.
"""
from .common import answer_choice, pending_entry, pending_id
from .openrmf import (ROBOT_READY, from_open_rmf, rmf_pending, rmf_priority, rmf_robot_state, rmf_slot,
                      waypoints_of)
from .openrmf_fleet import from_open_rmf_fleet, to_open_rmf_fleet
from .openrmf_orders import (API_ACKNOWLEDGE, API_RESPONDING, CHARGING_TOPIC, MODE_CHARGE, TASK_TOPIC,
                             api_request, open_rmf_call, read_api_response, to_open_rmf, to_open_rmf_charge)
from .opentcs import (MM, from_opentcs, opentcs_accepts, opentcs_pending, opentcs_ready, opentcs_slot,
                      opentcs_takes)
from .opentcs_fleet import from_opentcs_fleet, park_order, park_positions, to_opentcs_fleet
from .opentcs_orders import (DISPATCHER, OpenTcsNames, opentcs_assignment, opentcs_call, to_opentcs,
                             to_opentcs_charge)

__all__ = ["API_ACKNOWLEDGE", "API_RESPONDING", "CHARGING_TOPIC", "DISPATCHER", "MM", "MODE_CHARGE", "ROBOT_READY",
           "TASK_TOPIC", "OpenTcsNames", "answer_choice", "api_request", "from_open_rmf", "from_opentcs",
           "from_open_rmf_fleet", "from_opentcs_fleet",
           "open_rmf_call", "opentcs_accepts", "opentcs_assignment", "opentcs_call", "opentcs_pending",
           "opentcs_ready", "opentcs_slot", "opentcs_takes", "park_order", "park_positions", "pending_entry",
           "pending_id", "read_api_response",
           "rmf_pending", "rmf_priority", "rmf_robot_state", "rmf_slot", "to_open_rmf", "to_open_rmf_charge",
           "to_open_rmf_fleet", "to_opentcs", "to_opentcs_charge", "to_opentcs_fleet",
           "waypoints_of"]
