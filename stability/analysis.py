"""The theoretical tongue as one job: `compute_tongue`, behind `interreality tongue`.

It composes the continuous closed form (`stability.tongue`), the sampled-data
boundary (`stability.sampled`), the uncertainty band
(`stability.uncertainty`) and, on request, the derivation
(`stability.symbolic`), and returns one `TongueResult` whose `to_dict` is the
JSON contract of the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .damping import linear_theory_damping
from .damping_model import AMPLITUDE_OF_INTEREST_RAD, DampingModel
from .display import ResultDisplay, tongue_text
from .model import ModelParameters, ParameterUncertainty, check_dt
from .paper import PAPER, check_positive
from .params import grid_axis
from .tongue import TongueBoundary, TongueTip, critical_wbar, tongue_tip

if TYPE_CHECKING:
    from .uncertainty import BoundaryBand

__all__ = ["TongueRequest", "TongueResult", "compute_tongue", "derivation_dict", "boundary_of"]


@dataclass(frozen=True)
class TongueRequest:
    """Parameters of a tongue computation, validated on construction.

    Attributes
    ----------
    beta : float
        Damping rate of both pendula [1/s].
    f_r : float
        Natural frequency of the real pendulum [Hz].
    dt : float
        Loop period [s]; 0 for the continuous theory only.
    delay_steps : int
        Output delay [steps] of the sampled loop.
    abar : ndarray, shape (m,)
        Couplings at which the edges are computed.
    wbar_min, wbar_max : float
        Range searched for edges.
    sigma_beta, sigma_f : float or None
        Standard uncertainties [1/s], [Hz]; None for no band.
    velocity : {"state", "difference"}
        Velocity mode of the simulated real pendulum in the sampled loop.
    seed : int
        Seed of the Monte-Carlo check of the band.
    n_samples_sampled : int
        Monte-Carlo draws of the sampled tongue's band (the continuous one
        draws 4000).
    a_r, a_v : float or None
        Split of abar (CLI.md's rule, at most one): fixed a_r (a_v = abar^2 / a_r)
        or fixed a_v; neither: a_v = a_r = abar. The linear edges do not
        depend on it; the criticality does.
    criticality : bool
        Add the first Lyapunov coefficient along the edges
        (`stability.criticality.tongue_criticality`).
    damping_r : DampingModel, optional
        The real pendulum's damping model (a calibration's); its linear part
        must be ``beta``. The linear theory uses that part and says so
        (`stability.linear_theory_damping`). Default: linear with beta.
    damping_source : str
        Where ``damping_r`` came from ("calibration", "flag", "default").
    damping_amplitude_rad : float
        Amplitude at which the equivalent linear beta of a nonlinear model is
        stated [rad].
    model : ModelParameters
        (Derived.) beta, f_r, dt, delay, velocity and damping as one object.
    uncertainty : ParameterUncertainty
        (Derived.) sigma_beta and sigma_f as one object.

    `TongueRequest.of` builds a request from these two objects.
    """

    beta: float = PAPER.beta_per_s
    f_r: float = PAPER.f_r_hz
    dt: float = 0.0
    delay_steps: int = 0
    abar: np.ndarray = field(default_factory=lambda: grid_axis(0.0, 0.4, 41))
    wbar_min: float = 0.3
    wbar_max: float = 3.0
    sigma_beta: float | None = None
    sigma_f: float | None = None
    velocity: str = "state"
    seed: int = 0
    n_samples_sampled: int = 400
    a_r: float | None = None
    a_v: float | None = None
    criticality: bool = False
    damping_r: DampingModel | None = None
    damping_source: str = "default"
    damping_amplitude_rad: float = AMPLITUDE_OF_INTEREST_RAD
    model: ModelParameters = field(init=False, repr=False, compare=False)
    uncertainty: ParameterUncertainty = field(init=False, repr=False, compare=False)

    @classmethod
    def of(
        cls,
        model: ModelParameters,
        uncertainty: ParameterUncertainty | None = None,
        damping_source: str = "default",
        **kw,
    ) -> TongueRequest:
        """The request for a model and its uncertainty (``kw``: the other fields)."""
        u = uncertainty or ParameterUncertainty()
        return cls(
            beta=model.beta_per_s,
            f_r=model.f_r_hz,
            dt=model.dt_s,
            delay_steps=model.delay_steps,
            velocity=model.velocity,
            sigma_beta=u.sigma_beta_per_s,
            sigma_f=u.sigma_f_hz,
            damping_r=model.damping_r,
            damping_source=damping_source,
            **kw,
        )

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.a_r is not None and self.a_v is not None:
            raise ValueError("ar: expected at most one of ar and av, found both")
        for name in ("a_r", "a_v"):
            v = getattr(self, name)
            if v is not None:
                set_(self, name, check_positive(name.replace("_", ""), v))
        set_(self, "wbar_min", check_positive("wbar-min", self.wbar_min))
        set_(self, "wbar_max", check_positive("wbar-max", self.wbar_max))
        if self.wbar_max <= self.wbar_min:
            raise ValueError(
                f"wbar-max: expected a number > wbar-min ({self.wbar_min!r}), "
                f"found {self.wbar_max!r}"
            )
        d = self.delay_steps
        if isinstance(d, bool) or int(d) != d or d < 0:
            raise ValueError(f"delay-steps: expected a whole number >= 0, found {d!r}")
        if self.velocity not in ("state", "difference"):
            raise ValueError(f"velocity: expected 'state' or 'difference', found {self.velocity!r}")
        if self.damping_r is not None and self.damping_r.beta_per_s != self.beta:
            raise ValueError(
                f"damping_r: expected the linear part beta = {self.beta!r}, "
                f"found {self.damping_r.beta_per_s!r}"
            )
        m = ModelParameters(
            self.beta, self.f_r, self.dt, int(d), self.velocity, self.damping_r
        )  # validates beta, f_r, dt >= 0
        check_dt(m.dt_s, m.f_r_hz, self.wbar_max)
        set_(self, "model", m)
        for k, v in (("beta", m.beta_per_s), ("f_r", m.f_r_hz), ("dt", m.dt_s)):
            set_(self, k, v)
        set_(self, "delay_steps", m.delay_steps)
        set_(self, "damping_r", m.damping_r)
        a = np.atleast_1d(np.asarray(self.abar, dtype=float))
        if a.size == 0:
            raise ValueError("abar: expected at least one value, found an empty range")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"abar: expected numbers >= 0, found {a.min()!r}")
        set_(self, "abar", a)
        set_(self, "uncertainty", ParameterUncertainty(self.sigma_beta, self.sigma_f))
        from .uncertainty import check_samples

        set_(self, "n_samples_sampled", check_samples(self.n_samples_sampled))

    @property
    def split(self):
        """The `stability.CouplingSplit` of the request."""
        from .model import CouplingSplit

        return CouplingSplit(a_r=self.a_r, a_v=self.a_v)

    @property
    def has_band(self) -> bool:
        """True when either uncertainty is given."""
        return self.uncertainty.given

    def damping(self):
        """What the linear theory uses of the damping model (`stability.DampingUse`)."""
        return linear_theory_damping(
            self.damping_r, self.damping_source, self.f_r, self.damping_amplitude_rad
        )


@dataclass(frozen=True, repr=False)
class TongueResult(ResultDisplay):
    """Everything `compute_tongue` found.

    Attributes
    ----------
    request : TongueRequest
    continuous : TongueBoundary
        Edges of the continuous theory (dt = 0).
    sampled : TongueBoundary or None
        Edges of the sampled loop (dt > 0), else None.
    tip : TongueTip
        Tip for the dt asked (sampled tip when dt > 0).
    continuous_tip : TongueTip
    band : BoundaryBand or None
        Band on the edges for the dt asked.
    continuous_band : BoundaryBand or None
    derivation : dict or None
        Plain-text (or LaTeX) derivation and errata.
    criticality : CriticalityResult or None
        l1 along the edges for the dt asked (with ``request.criticality``).
    continuous_criticality : CriticalityResult or None
        The same for the continuous tongue.
    """

    request: TongueRequest
    continuous: TongueBoundary
    sampled: TongueBoundary | None
    tip: TongueTip
    continuous_tip: TongueTip
    band: BoundaryBand | None
    continuous_band: BoundaryBand | None
    derivation: dict | None
    criticality: object | None = None
    continuous_criticality: object | None = None

    @property
    def boundaries(self) -> TongueBoundary:
        """The edges for the dt asked."""
        return self.sampled if self.sampled is not None else self.continuous

    def summary(self) -> str:
        """The table ``interreality tongue`` prints: tip, edges per abar, notes."""
        return tongue_text(self.to_dict())

    def _facts(self) -> str:
        r, t = self.request, self.tip
        kind = "continuous" if r.dt == 0 else f"dt = {r.dt:g} s"
        return (
            f"{kind}, beta = {r.beta:g} 1/s, f_r = {r.f_r:g} Hz, {len(self.boundaries.abar)} "
            f"abar, tip at abar = {t.abar:.4g}, wbar = {t.wbar:.4g}"
        )

    def to_dict(self) -> dict:
        """The JSON object of `interreality tongue --json` (no NaN, no inf)."""
        r = self.request
        out = {
            **r.model.to_dict(),
            "wbar_min": r.wbar_min,
            "wbar_max": r.wbar_max,
            "tip": _tip_dict(self.tip),
            "continuous_tip": _tip_dict(self.continuous_tip),
            "split": r.split.to_dict(),
            "damping": r.damping().to_dict(),
            "boundaries": _rows(self.boundaries, self.band, self.criticality, r),
            "continuous": _rows(
                self.continuous, self.continuous_band, self.continuous_criticality, r
            ),
        }
        if self.criticality is not None:
            out["bautin"] = [b.to_dict() for b in self.criticality.bautin]
            out["continuous_bautin"] = [b.to_dict() for b in self.continuous_criticality.bautin]
        if r.has_band:
            out.update(r.uncertainty.to_dict())
            out["sigma_valid_above_abar"] = _num(self.band.valid_above_abar)
            out["seed"] = r.seed
            out["band_monte_carlo"] = {
                "tongue": self.band.monte_carlo,
                "n_samples": self.band.n_samples,
                "percentiles": [16, 84],
            }
        if self.derivation is not None:
            out["derivation"] = self.derivation
        return out


def _num(x):
    return float(x) if x is not None and math.isfinite(x) else None


def _tip_dict(t: TongueTip) -> dict:
    return {"wbar": _num(t.wbar), "abar": _num(t.abar)}


def _rows(b: TongueBoundary, band: BoundaryBand | None, crit, request) -> list[dict]:
    rows = b.rows()
    av, ar = request.split.couplings(b.abar)
    for i, row in enumerate(rows):
        row["a_v"] = float(av[i])
        row["a_r"] = float(ar[i])
    if crit is not None:
        for row, c in zip(rows, crit.rows(), strict=True):
            row.update({k: c[k] for k in ("l1_low", "l1_high", "amp_low", "amp_high")})
    if band is not None:
        for i, row in enumerate(rows):
            row["wbar_low_sigma"] = (
                None if row["wbar_low"] is None else _num(band.wbar_low_sigma[i])
            )
            row["wbar_high_sigma"] = (
                None if row["wbar_high"] is None else _num(band.wbar_high_sigma[i])
            )
            row["sigma_linear_valid"] = bool(band.linear_valid[i])
            for key, arr in (
                ("wbar_low_band", band.wbar_low_band),
                ("wbar_high_band", band.wbar_high_band),
            ):
                v = arr[i] if arr is not None else (math.nan, math.nan)
                row[key] = (
                    None
                    if row[key.replace("_band", "")] is None or not np.all(np.isfinite(v))
                    else [float(v[0]), float(v[1])]
                )
    return rows


def boundary_of(
    abar, model: ModelParameters, *, wbar_min=0.3, wbar_max=3.0, tip=None
) -> TongueBoundary:
    """The tongue's edges for a model: continuous for dt = 0, sampled for dt > 0.

    One call for what the theory, the criticality, the traced sweep and the
    figures all ask: `critical_wbar` (closed form, eq. 6) when
    ``model.dt_s == 0``, else `stability.sampled.sampled_boundaries` (rho(M) =
    1 of the loop step), with the model's delay, velocity mode and the real
    pendulum's linear damping.

    Parameters
    ----------
    abar : array_like, shape (m,)
    model : ModelParameters
    wbar_min, wbar_max : float
        Range searched.
    tip : SampledTip, optional
        The sampled tongue's tip when already computed (dt > 0).

    Returns
    -------
    TongueBoundary
    """
    m = model
    if m.dt_s > 0:
        from .sampled import sampled_boundaries

        return sampled_boundaries(
            abar,
            m.beta_per_s,
            m.f_r_hz,
            m.dt_s,
            delay_steps=m.delay_steps,
            velocity=m.velocity,
            beta_r=m.beta_r_per_s,
            wbar_min=wbar_min,
            wbar_max=wbar_max,
            tip=tip,
        )
    return critical_wbar(
        abar, m.beta_per_s, m.f_r_hz, beta_r=m.beta_r_per_s, wbar_min=wbar_min, wbar_max=wbar_max
    )


def derivation_dict(latex: bool = False) -> dict:
    """The derivation's main results and the errata, as strings.

    Rendered by `stability.symbolic.derive` once per change of the derivation
    and kept in the cache folder (`stability._derived_cache.derived_text`), so
    that a report or ``tongue --derive`` needs no sympy once cached.

    Parameters
    ----------
    latex : bool
        LaTeX instead of plain text.

    Returns
    -------
    dict
    """
    from ._derived_cache import derived_text

    return derived_text(
        "derivation-latex" if latex else "derivation-text",
        [__file__],
        lambda: _render_derivation(latex),
    )


def _render_derivation(latex: bool) -> dict:
    """`derivation_dict` computed with sympy (no cache)."""
    from .symbolic import ERRATA, derive

    d = derive()
    out = d.as_latex() if latex else d.as_text()
    out["errata"] = [
        {"where": e.where, "printed": e.printed, "derived": e.derived, "note": e.note}
        for e in ERRATA
    ]
    return out


def compute_tongue(
    request: TongueRequest | None = None, *, derive_: bool = False, latex: bool = False
) -> TongueResult:
    """Compute the theoretical Arnold tongue.

    Parameters
    ----------
    request : TongueRequest, optional
        Default: the paper's parameters, continuous theory, abar = 0:0.4:41.
    derive_ : bool
        Include the symbolic derivation and the errata.
    latex : bool
        Derivation in LaTeX (implies ``derive_``).

    Returns
    -------
    TongueResult

    Notes
    -----
    Continuous edges: `stability.tongue.critical_wbar` (closed form from
    Delta_3 = 0). Sampled edges (dt > 0): `stability.sampled.sampled_boundaries`
    (rho(M) = 1 of the linearised loop step). Band: `boundary_band`, with
    analytic sensitivities for the continuous edges and central differences
    for the sampled ones.
    """
    # the sampled-data theory (numba, scipy) and the band load only when asked for
    r = request or TongueRequest()
    if r.dt > 0:
        from .sampled import sampled_tip
        from .sampled_many import sampled_sensitivities
    if r.has_band:
        from .uncertainty import boundary_band
    cont = critical_wbar(r.abar, r.beta, r.f_r, wbar_min=r.wbar_min, wbar_max=r.wbar_max)
    ctip = tongue_tip(r.beta, r.f_r)
    sampled = None
    tip = ctip
    if r.dt > 0:
        # the tip once, over the tongue's own range, whatever range the rows ask for
        st = sampled_tip(r.beta, r.f_r, r.dt, delay_steps=r.delay_steps, velocity=r.velocity)
        sampled = boundary_of(r.abar, r.model, wbar_min=r.wbar_min, wbar_max=r.wbar_max, tip=st)
        tip = TongueTip(st.wbar, st.abar)
    band = cband = None
    if r.has_band:
        sb, sf = r.uncertainty.sigma_beta, r.uncertainty.sigma_f
        cband = boundary_band(
            r.abar,
            r.beta,
            r.f_r,
            sb,
            sf,
            boundary=cont,
            seed=r.seed,
            wbar_min=r.wbar_min,
            wbar_max=r.wbar_max,
        )
        if sampled is not None:
            sens = sampled_sensitivities(sampled, r.beta, r.f_r, velocity=r.velocity)
            sampled_mc = {"dt": r.dt, "delay_steps": r.delay_steps, "velocity": r.velocity}
            band = boundary_band(
                r.abar,
                r.beta,
                r.f_r,
                sb,
                sf,
                boundary=sampled,
                sensitivities=lambda _b: sens,
                seed=r.seed,
                n_samples=r.n_samples_sampled,
                sampled=sampled_mc,
                wbar_min=r.wbar_min,
                wbar_max=r.wbar_max,
            )
        else:
            band = cband
    deriv = derivation_dict(latex) if (derive_ or latex) else None
    crit = ccrit = None
    if r.criticality:
        from .onset import tongue_criticality

        # the Bautin points of the tongue's own range, as its tip (stability.onset)
        kw = dict(split=r.split, wbar_min=r.wbar_min, wbar_max=r.wbar_max, bautin_over="tongue")
        ccrit = tongue_criticality(r.abar, r.beta, r.f_r, 0.0, boundary=cont, **kw)
        crit = ccrit
        if sampled is not None:
            crit = tongue_criticality(
                r.abar,
                r.beta,
                r.f_r,
                r.dt,
                boundary=sampled,
                delay_steps=r.delay_steps,
                velocity=r.velocity,
                **kw,
            )
    return TongueResult(r, cont, sampled, tip, ctip, band, cband, deriv, crit, ccrit)
