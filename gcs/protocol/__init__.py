"""Sans-IO MAVLink mission protocol (GCS and vehicle roles).

Every state machine here is fed ``start(now)`` / ``on_message(msg, now)`` /
``on_timer(now)`` and returns the pymavlink messages to send; it owns no
socket and no clock (h11 / aioquic style).  The driver packs the returned
messages with its own ``MAVLink`` instance and calls ``on_timer`` at
``next_deadline()``.

GCS role: :class:`MissionClient` (one per vehicle) builds and runs
:class:`MissionUpload`, :class:`MissionDownload`, :class:`MissionClear` and
:class:`MissionSetCurrent`.  Vehicle role: :class:`MissionServer`.
"""

from gcs.protocol.base import Operation, ProgressCallback
from gcs.protocol.client import (
    ClearState,
    MissionClear,
    MissionClient,
    MissionSetCurrent,
    SetCurrentState,
)
from gcs.protocol.download import DownloadState, MissionDownload
from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import (
    MavMessage,
    item_from_message,
    item_to_message,
    opaque_id_of,
    quantize_item,
)
from gcs.protocol.mission_lists import MissionChanged, mission_opaque_id
from gcs.protocol.result import (
    Result,
    TransferConfig,
    TransferOutcome,
    mav_result_from_result,
    result_from_mav_result,
)
from gcs.protocol.server import MissionServer, ServerState
from gcs.protocol.upload import MissionUpload, UploadState
from gcs.protocol.validate import ItemProblem, check_items

__all__ = [
    "ClearState",
    "DownloadState",
    "ItemProblem",
    "MavMessage",
    "MissionChanged",
    "MissionClear",
    "MissionClient",
    "MissionDownload",
    "MissionItemInt",
    "MissionServer",
    "MissionSetCurrent",
    "MissionType",
    "MissionUpload",
    "Operation",
    "ProgressCallback",
    "Result",
    "ServerState",
    "SetCurrentState",
    "TransferConfig",
    "TransferOutcome",
    "UploadState",
    "check_items",
    "item_from_message",
    "item_to_message",
    "mav_result_from_result",
    "mission_opaque_id",
    "opaque_id_of",
    "quantize_item",
    "result_from_mav_result",
]
