"""The results of the design pipeline: each part's design and the analysed Design (frozen dataclasses, SI units).

The parts only thesis 001's designs have (CDM, state feedback, zero power, observer, DOB) keep
their results in ``pipeline.cdm_results``, which a design of the paper cascade never imports."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from levtune.config import Config
from levtune.loop import cascade
from levtune.loop.analysis import LoopAnalysis
from levtune.plant.operating_point import OperatingPoint
from levtune.synthesis.oscillator_pid import OscillatorPID

if TYPE_CHECKING:  # for the annotations only: whoever builds a Design or a NoiseAnalysis imports them
    from levtune.loop.assembly import LoopParts
    from levtune.pipeline.excitation import ExcitationPrediction
    from levtune.pipeline.headroom import VoltageHeadroom
    from levtune.loop.noise import NoiseStd
    from levtune.pipeline.cdm_results import (
        CDMInfo,
        DOBDesign,
        ObserverDesign,
        PDGains,
        StateFeedbackDesign,
        ZeroPowerDesign,
    )


@dataclass(frozen=True)
class CurrentLoopDesign:
    """Current PI: computed kp [Ohm], tn [s]; applied_* are what the MCU runs."""

    method: str
    kp: float
    tn: float
    applied_kp: float
    applied_tn: float
    small_time_constant: float
    sample_time: float
    tau: float = float("nan")
    cdm: CDMInfo | None = None
    """tau: tau_c of a CDM PI [s] (NaN otherwise); cdm: its CDMInfo."""

    @property
    def ki(self) -> float:
        return self.kp / self.tn

    @property
    def applied_ki(self) -> float:
        return self.applied_kp / self.applied_tn


@dataclass(frozen=True)
class GapLoopDesign:
    """Air-gap PID and its idealised PD figures (ERRATA 000-4, 000-5); for the thesis methods
    pid is None and those figures NaN, tau is the CDM time constant [s], pd the CDM PD gains
    (thesis.PDGains, method "cdm-pd") and cdm the thesis.CDMInfo."""

    method: str
    pid: OscillatorPID | None
    sample_time: float
    derivative_filter_n: float
    derivative_on: str
    pd_double_pole: float
    pd_static_error: float
    tau: float = float("nan")
    pd: PDGains | None = None
    cdm: CDMInfo | None = None


@dataclass(frozen=True)
class ZeroCurrentDesign:
    """Zero-current integrator K_r [m/(A s)] and the slow pole it adds (closed-form estimate)."""

    gain: float
    pole_estimate: float


@dataclass(frozen=True)
class Design:
    """A complete design with its three closed-loop analyses; ``closed_loop`` (as run) decides."""

    config: Config
    operating_point: OperatingPoint
    current_loop: CurrentLoopDesign | None
    gap_loop: GapLoopDesign | None
    zero_current: ZeroCurrentDesign | None
    closed_loop: LoopAnalysis
    closed_loop_paper: LoopAnalysis | None
    closed_loop_continuous: LoopAnalysis | None
    current_loop_analysis: LoopAnalysis | None
    current_loop_bandwidth: float
    current_step_applied: cascade.CurrentStep | None
    current_step_computed: cascade.CurrentStep | None
    kc_stability_limit: float
    kc_stability_interval: tuple[float, float]
    kc_stability_interval_continuous: tuple[float, float]
    gains: cascade.CascadeGains | None
    warnings: tuple[str, ...] = field(default=())
    kind: str = "paper-cascade"
    state_feedback: StateFeedbackDesign | None = None
    zero_power: ZeroPowerDesign | None = None
    observer: ObserverDesign | None = None
    dob: DOBDesign | None = None
    cdm: dict[str, CDMInfo] = field(default_factory=dict)
    notes: tuple[str, ...] = field(default=())
    loop_parts: LoopParts | None = None
    noise: NoiseAnalysis | None = None
    voltage: VoltageHeadroom | None = None
    excitation: ExcitationPrediction | None = None
    """kind: "paper-cascade" (paper 000), or thesis 001's "cdm-cascade", "state-feedback",
    "zero-power" (levtune.pipeline.parts): for those, gains is None, the kc fields NaN, closed_loop_paper
    the idealised CDM design model, current_loop* None where there is no current loop, and
    state_feedback, zero_power, observer, dob, cdm ({loop: CDMInfo}) hold the thesis designs.
    notes: facts worth printing that are not warnings (a solved bias current, a settling gap).
    loop_parts: the assembly.LoopParts the models were built from (the thesis kinds'
    counterpart of gains: assembly.as_run_model(d.loop_parts) is the analysed loop).
    noise: the closed-loop noise analysis when a measurement noise is configured, else None.
    voltage: the DC link's headroom at the default gap step (pipeline.headroom).
    excitation: the predicted peaks of the [excitation] measurement (pipeline.excitation), None
    without the section or on a loop unstable as run."""


@dataclass(frozen=True)
class NoiseAnalysis:
    """The closed-loop measurement noise of the as-run loop (levtune.pipeline.noise).

    sigma_gap [m] per gap sample, sigma_current [A] per current sample: the noise analysed;
    missing: the config keys of a sigma not given (taken as 0); gap_delay: the gap
    measurement's extra delay [gap-loop samples], gap_delay_s [s]; configured: the stationary
    standard deviations of the loop as configured; without_estimators: the same loop without
    observer and DOB (None when it has neither); sources: where sigma_gap and sigma_current
    come from (config keys, or the sensorless estimate).
    """

    sigma_gap: float
    sigma_current: float
    missing: tuple[str, ...]
    gap_delay: int
    gap_delay_s: float
    configured: NoiseStd
    without_estimators: NoiseStd | None
    sources: tuple[str, str] = ("sensors.gap.noise", "sensors.current.noise")
