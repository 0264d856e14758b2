"""Run records under the rig's names; the format is `stability.records`, its one module.

The rig writes records as its runs go (`rig.run`, `rig.loop`) and follows
them while they grow (`rig.follow`); ident/ reads free-decay records; both
use the ground floor's module. Its public names are the rig's too.
"""

from stability import records as _records

__all__ = list(_records.__all__)

globals().update({name: getattr(_records, name) for name in __all__})
