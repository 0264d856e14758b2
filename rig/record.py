"""Run records under the rig's names; the format is `stability.records`, its one module.

The rig writes records as its runs go (`rig.run`, `rig.loop`) and follows
them while they grow (`rig.follow`); ident/ reads free-decay records; both
use the ground floor's module, re-exported here under the rig's names.
"""

from stability.records import (
    COLUMNS,
    RecordData,
    RunRecord,
    is_record,
    partial_record_path,
    read_record,
    sidecar_path,
    update_sidecar,
)

__all__ = [
    "COLUMNS",
    "RunRecord",
    "RecordData",
    "read_record",
    "sidecar_path",
    "partial_record_path",
    "is_record",
    "update_sidecar",
]
