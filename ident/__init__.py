"""ident: calibration of a real pendulum (beta and f_r from free decays).

Builds on stability/ (the equations and the damping model). The estimator
is the subject of its own issue; this package has no public names yet.
"""

__all__: list[str] = []
