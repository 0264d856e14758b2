"""rig: coupled runs and sweeps on simulated or real pendula.

Builds on stability/ (the parameters and the loop step, which it runs and
never copies). The runs are the subject of their own issue; this package has
no public names yet.
"""

__all__: list[str] = []
