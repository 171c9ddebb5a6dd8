"""The measurement noise and the gap sensor's delay in the pipeline: where the noise sigma and the
delay come from in a config, and the closed-loop noise analysis of the designed loop
(``loop.noise``) with and without observer and DOB (thesis 001 Sec. 4.2).

Sources: ``[sensors.gap] noise`` [m per gap sample] and ``[sensors.current] noise`` [A per
current sample]; the extra gap-measurement delay ``[sensors.gap] delay`` (a whole number of
gap-loop sample times) or ``delay_samples``. Pure: no file access, no printing.
"""

from __future__ import annotations

import numpy as np

from levtune.config import Config
from levtune.errors import ConfigError
from levtune.loop.assembly import LoopParts
from levtune.loop.noise import NoiseStd, noise_std
from levtune.pipeline.results import NoiseAnalysis

SAME_TIME = 1e-9
"""Relative tolerance within which a delay is a whole number of sample times (as two sample
times that agree to 1e-9 are one)."""


def gap_delay_samples(config: Config, dt: float) -> int:
    """The extra gap-measurement delay in samples of the gap loop's ``dt`` [s] (0 without one):
    ``[sensors.gap] delay_samples``, or ``delay`` [s] when it is a whole number of sample times
    (ConfigError naming sensors.gap.delay otherwise)."""
    from levtune.config.firmware import MAX_DELAY_SAMPLES

    sensor = config.sensors.gap if config.sensors is not None else None
    if sensor is None or (sensor.delay is None and sensor.delay_samples is None):
        return 0
    if sensor.delay_samples is not None:
        return int(sensor.delay_samples)
    assert sensor.delay is not None
    samples = round(sensor.delay / dt)
    if abs(sensor.delay - samples * dt) > SAME_TIME * max(sensor.delay, dt) or samples > MAX_DELAY_SAMPLES:
        below, above = int(np.floor(sensor.delay / dt)) * dt, int(np.ceil(sensor.delay / dt)) * dt
        valid = (f"a whole number of gap-loop sample times ({dt:g} s), e.g. {below:g} s or {above:g} s"
                 if samples <= MAX_DELAY_SAMPLES else
                 f"at most {MAX_DELAY_SAMPLES} gap-loop samples ({MAX_DELAY_SAMPLES * dt:g} s)")
        raise ConfigError(f"{sensor.delay:g} s is {sensor.delay / dt:.6g} gap-loop samples; the delay must be "
                          f"{valid}", key="sensors.gap.delay")
    return int(samples)


def noise_sigmas(config: Config) -> tuple[float | None, float | None]:
    """(sigma_x [m] per gap sample, sigma_i [A] per current sample) as configured, None where
    not given."""
    sensors = config.sensors
    if sensors is None:
        return None, None
    gap = sensors.gap.noise if sensors.gap is not None else None
    current = sensors.current.noise if sensors.current is not None else None
    return gap, current


NOISE_KEYS = ("sensors.gap.noise", "sensors.current.noise")


def required_noise(config: Config, requirement: str) -> tuple[float, float]:
    """Both noise sigma for a noise requirement (``requirements.max_gap_noise`` ...): the gap
    and the current noise both shape every noise figure, so a missing one is a ConfigError
    naming its key (0 is a valid value: a noiseless sensor)."""
    sigmas = noise_sigmas(config)
    for key, sigma in zip(NOISE_KEYS, sigmas):
        if sigma is None:
            raise ConfigError(f"requirements.{requirement} needs the noise of every measurement the loop "
                              f"reads: set {key} (the standard deviation per sample; 0 for a noiseless "
                              "sensor)", key=key)
    gap, current = sigmas
    assert gap is not None and current is not None
    return gap, current


def requirement_noise_std(config: Config, loop: LoopParts | None, requirement: str) -> NoiseStd:
    """The stationary noise standard deviations of the as-run ``loop`` (a Design's loop_parts)
    that the noise requirement ``requirement`` ("max_gap_noise", ...) is checked on, with both
    noise sigma required (``required_noise``)."""
    gap, current = required_noise(config, requirement)
    assert loop is not None  # pipeline.run.design gives every Design its loop_parts
    return noise_std(loop, gap, current)


def noise_result(config: Config, loop: LoopParts) -> NoiseAnalysis | None:
    """The noise analysis of the designed loop when a noise sigma is configured (a missing one
    counts as 0 and is named in ``missing``), else None: the as-run loop as configured and,
    where it has an observer or a DOB, without them (the raw differentiating PD / PID, or the
    backward difference of state feedback)."""
    gap, current = noise_sigmas(config)
    if gap is None and current is None:
        return None
    missing = tuple(key for key, sigma in zip(NOISE_KEYS, (gap, current)) if sigma is None)
    gap, current = gap or 0.0, current or 0.0
    configured = noise_std(loop, gap, current)
    has_estimators = loop.observer is not None or loop.dob is not None
    without = noise_std(loop.without("observer", "dob"), gap, current) if has_estimators else None
    return NoiseAnalysis(gap, current, missing, loop.gap_delay, loop.gap_delay * loop.dt, configured, without)


def sensor_notes(loop: LoopParts) -> list[str]:
    """What the report should say about the gap sensor: its delay, when there is one."""
    if not loop.gap_delay:
        return []
    return [f"the gap measurement arrives {loop.gap_delay} gap-loop sample(s) ({loop.gap_delay * loop.dt:g} s) "
            "late (sensors.gap.delay): model (c), its margins and poles include that delay"]
