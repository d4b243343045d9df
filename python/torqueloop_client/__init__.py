"""Write your own controller for a torqueloop plant (docs/PROTOCOL.md, version 2)."""

from .messages import (
    COMMAND_SLOTS,
    MAX_DOF,
    PROTOCOL_VERSION,
    CommandMsg,
    CommandSlot,
    Generation,
    StateMsg,
    StateSlot,
    StateFlags,
    CommandFlags,
    experiment_hash,
)
from .client import (
    Client,
    ClientError,
    Handshake,
    PlantLost,
    Refused,
    State,
    check_handshake,
    experiment_of,
)

__all__ = [
    "COMMAND_SLOTS",
    "MAX_DOF",
    "PROTOCOL_VERSION",
    "Client",
    "ClientError",
    "CommandFlags",
    "CommandMsg",
    "CommandSlot",
    "Generation",
    "Handshake",
    "PlantLost",
    "Refused",
    "State",
    "StateFlags",
    "StateMsg",
    "StateSlot",
    "check_handshake",
    "experiment_hash",
    "experiment_of",
]
