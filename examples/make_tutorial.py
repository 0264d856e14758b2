"""Write examples/tutorial.ipynb from the cells below (run once after editing them).

    python examples/make_tutorial.py

The notebook is executed by the test suite (tests/test_docs.py), so that it
cannot drift from the code.
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

CELLS = [
    (
        "md",
        """# interreality: a tutorial

A simulated pendulum (the *virtual* one) and a real one drive each other in real
time; for some couplings they lock into a *mixed* state that neither shows alone
(V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
doi:10.1103/PhysRevE.75.057201). This notebook goes from the paper's theory to a
run, a sweep and a calibration, with the Python API that the `interreality` command
uses. Nothing is written outside a temporary folder.""",
    ),
    (
        "code",
        """import tempfile
from pathlib import Path

import reports
import rig
import stability
from ident import calibrate

work = Path(tempfile.mkdtemp(prefix="interreality-tutorial-"))""",
    ),
    (
        "md",
        """## 1. The paper's Arnold tongue

`compute_tongue` gives, for each coupling abar, the band of frequency ratios wbar
in which the coupled pendula lock (eq. (6) of the paper), here for the paper's
damping beta = 0.45 1/s and natural frequency f_r = 1.57 Hz, continuous theory
(dt = 0) and the sampled loop of the experiment (dt = 0.035 s).""",
    ),
    (
        "code",
        """abar = stability.grid_axis(0.0, 0.4, 9)
tongue = stability.compute_tongue(stability.TongueRequest(abar=abar))
sampled = stability.compute_tongue(stability.TongueRequest(abar=abar, dt=0.035))
print(tongue.summary())
tongue""",
    ),
    ("code", "reports.plot(sampled);"),
    (
        "md",
        """## 2. One coupled run

Inside the tongue the run ends mixed: theta and phi lock at a common frequency.
Without `out=` nothing is kept on disk; the samples are in `run.data`.""",
    ),
    (
        "code",
        """p = stability.LoopParameters.from_abar(1.0, 0.3)
run = rig.run_experiment(rig.RunSpec(p, duration_s=45.0))
print(run.summary())
reports.plot(run);""",
    ),
    (
        "md",
        """## 3. A small sweep against the theory

The batch engine runs one simulated experiment per grid point; the mixed region
lies between the sampled loop's edges.""",
    ),
    (
        "code",
        """spec = rig.SweepSpec(
    stability.grid_axis(0.6, 1.5, 19),
    stability.grid_axis(0.1, 0.4, 4),
    stability.LoopParameters(),
    duration_s=45.0,
)
sw = rig.sweep(spec, work / "sweep.zarr")
print(sw.summary())
reports.plot(sw, continuous=tongue.continuous, sampled=sampled.boundaries);""",
    ),
    (
        "md",
        """## 4. Calibrating the (simulated) real pendulum

A real pendulum's beta and f_r are measured from a free decay. Here the simulated
one has a true beta of 0.5 1/s and f_r of 1.6 Hz, a 4096-count encoder and 2 mrad
of noise; `calibrate` recovers them with their standard uncertainties.""",
    ),
    (
        "code",
        """sim = rig.SimOptions(
    counts_per_rev=4096,
    noise_rad=0.002,
    true_beta_per_s=0.5,
    true_f_r_hz=1.6,
    theta0_rad=0.3,
    seed=1,
)
decay_spec = rig.RunSpec(stability.LoopParameters(), duration_s=20.0, sim=sim)
decay = rig.record_decay(decay_spec, work / "decay.csv")
cal = calibrate([decay.record])
print(cal.summary())
assert abs(cal.beta - 0.5) < 5 * cal.beta_sigma + 0.02 and abs(cal.f_r - 1.6) < 0.01
reports.plot(cal);""",
    ),
    (
        "md",
        """## 5. The calibrated tongue and its uncertainty band

With the calibration's beta, f_r and their standard uncertainties, the tongue of
*this* pendulum and the band of its edges:""",
    ),
    (
        "code",
        """req = stability.TongueRequest(
    abar=abar,
    beta=cal.beta,
    f_r=cal.f_r,
    dt=0.035,
    sigma_beta=cal.beta_sigma,
    sigma_f=cal.f_r_sigma,
)
mine = stability.compute_tongue(req)
print(mine.summary())""",
    ),
    (
        "md",
        """## 6. The report

`interreality report --quick` puts theory, simulation and an emulated experiment
side by side in one HTML page and a PDF (a few minutes); `interreality report
--decay DECAY.csv --experiment RUN.csv ...` compares your own recordings. See
docs/report.md.""",
    ),
]


def build() -> nbformat.NotebookNode:
    nb = new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    nb.cells = [new_markdown_cell(t) if k == "md" else new_code_cell(t) for k, t in CELLS]
    return nb


if __name__ == "__main__":
    out = Path(__file__).with_name("tutorial.ipynb")
    nbformat.write(build(), out)
    print(out)
