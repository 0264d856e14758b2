"""The final states of a coupled run: their names and their codes, defined once.

A run ends in one of four states (the paper's "mixed reality" and "dual
reality" states, Gintautas & Hubler, Phys. Rev. E 75, 057201 (2007), and two
the rig adds):

=============  ====  =========================================================
name           code  meaning
=============  ====  =========================================================
dual           0     both pendula come to rest (outside the tongue)
mixed          1     both lock into one oscillation (inside the tongue)
undetermined   2     the run ended before its envelope decided either way
runaway        3     the amplitude left the physical range (a NaN, or |angle|
                     beyond the classifier's limit)
=============  ====  =========================================================

The names are what JSON, records and fits say (`rig.classify`,
`ident.tongue_fit`); the codes are the int8 values of the ``state`` variable
of a sweep's dataset (its ``flag_values`` / ``flag_meanings``). Both ident/
and rig/ read and write them, so they live here, on the ground floor.
"""

from __future__ import annotations

__all__ = [
    "STATES",
    "STATE_CODES",
    "FLAG_VALUES",
    "FLAG_MEANINGS",
    "state_name",
    "INSIDE_STATES",
]

#: The state names, in code order (``STATES[code]`` is the name of ``code``).
STATES = ("dual", "mixed", "undetermined", "runaway")

#: int8 code of each state in datasets (flag_values / flag_meanings).
STATE_CODES = {name: code for code, name in enumerate(STATES)}

#: The ``flag_values`` and ``flag_meanings`` attributes of a dataset's state variable
#: (CF conventions): the codes, and the names in code order separated by spaces.
FLAG_VALUES = list(STATE_CODES.values())
FLAG_MEANINGS = " ".join(STATES)

#: The states of a run inside the tongue (a runaway grew: it is not outside).
INSIDE_STATES = ("mixed", "runaway")


def state_name(code: int) -> str:
    """The name of a state code (`STATE_CODES`).

    Raises
    ------
    ValueError
        ``code`` is not one of 0, 1, 2, 3.
    """
    c = int(code)
    if not 0 <= c < len(STATES):
        raise ValueError(f"state code: expected one of 0-{len(STATES) - 1}, found {code!r}")
    return STATES[c]
