"""The free parameters of a tune: config keys, their bounds, and the config a point of the search
space stands for.

A search point x lies in the unit box [0, 1]^d; each coordinate maps onto its key's bounds,
geometrically (every tunable key is a positive scale: a gain, a time constant, a ratio) so that
the search moves by factors. Sample times are not searched: a tune runs once for each offered
combination (``choices``), since the batch engine needs one sample time per batch.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from levtune.config import Config, Tune
from levtune.errors import ConfigError

TUNABLE = {
    "gap_loop.kc": "oscillator-pid",
    "gap_loop.tn_over_tv": "oscillator-pid",
    "gap_loop.derivative_filter_n": "oscillator-pid",
    "gap_loop.tau": "cdm",
    "current_loop.applied_kp": "any",
    "current_loop.applied_tn": "any",
    "current_loop.tau": "cdm-current",
    "zero_current.gain": "any",
    "zero_power.tau": "any",
    "observer.tau": "any",
    "dob.tau": "any",
}
"""The keys ``levtune tune`` may free, and which kind of their section has them ("any": the
section itself; "oscillator-pid": a gap loop of that method; "cdm": a CDM PD or state-feedback
gap loop; "cdm-current": a CDM current loop)."""

SAMPLE_TIMES = ("gap_loop.sample_time", "current_loop.sample_time", "zero_power.sample_time")
"""Keys offered as a discrete set of periods."""

DEFAULT_SPAN = {"gap_loop.kc": (None, 3.0), "gap_loop.tn_over_tv": (4.0, 4.0),
                "gap_loop.derivative_filter_n": (4.0, 4.0), "zero_current.gain": (10.0, 10.0)}
"""Default bounds as factors (below, above) around the closed-form value; every other key 3, 3.
K_c has no factor below: its bound is KC_FLOOR (Eq. 40 has no stable design below 2)."""

KC_FLOOR = 2.2
"""Lowest K_c of the default bounds [-]: the oscillator PID of paper 000 Eq. 38 needs K_c > 2."""


@dataclass(frozen=True)
class Parameter:
    """A free key with its bounds [low, high] (SI, low < high) and its value in the closed-form
    design (``start``, clipped into the bounds)."""

    key: str
    low: float
    high: float
    start: float

    def value(self, u):
        """The key's value at unit coordinate u in [0, 1] (geometric between the bounds)."""
        return self.low * (self.high / self.low) ** np.clip(u, 0.0, 1.0)

    def unit(self, value) -> float:
        """The unit coordinate of ``value``."""
        return float(np.clip(math.log(value / self.low) / math.log(self.high / self.low), 0.0, 1.0))


def _section_has(config: Config, key: str) -> bool:
    section, _ = key.split(".")
    s = getattr(config, section, None)
    if s is None:
        return False
    kind = TUNABLE[key]
    if kind == "oscillator-pid":
        return s.method == "oscillator-pid"
    if kind == "cdm":
        return s.method in ("cdm-pd", "state-feedback")
    if kind == "cdm-current":
        return s.method == "cdm"
    return True


def read_value(config: Config, key: str, value: Any, where: str) -> float:
    """``value`` read as the config reads ``key`` (units, range), else ConfigError at ``where``."""
    section_name, field = key.split(".")
    section = getattr(config, section_name)
    try:
        parsed = type(section).model_validate({**section.model_dump(exclude_none=True), field: value})
    except ValidationError as exc:
        problem = exc.errors()[0]
        raise ConfigError(f"{value!r} is not a valid {key}: {problem['msg']}", key=where) from None
    return float(getattr(parsed, field))


def design_value(config: Config, key: str, parts) -> float:
    """The key's value in the closed-form design: the config's, or what the design computes
    where the config leaves it out (the magnitude-optimum kp, tn; the zero-power loop's ke)."""
    section_name, field = key.split(".")
    value = getattr(getattr(config, section_name), field, None)
    if value is not None:
        return float(value)
    if section_name == "current_loop" and parts.cur is not None:
        return float(getattr(parts.cur, field))
    raise ConfigError(f"{key} has no value in this design to tune around; give it in the config or "
                      "give its bounds under [tune.bounds]", key=f"tune.bounds.{key}")


def default_keys(config: Config) -> list[str]:
    """The free keys without [tune.bounds]: every tunable key the config's controller has; of a
    CDM current loop that computes its own gains, its tau (the applied gains would override it),
    of any other current loop the applied kp and tn."""
    cur = config.current_loop
    cdm_computed = cur is not None and cur.method == "cdm" and cur.applied_kp is None

    def wanted(key: str) -> bool:
        if key in ("current_loop.applied_kp", "current_loop.applied_tn"):
            return not cdm_computed
        if key == "current_loop.tau":
            return cdm_computed
        return True

    return [key for key in TUNABLE if _section_has(config, key) and wanted(key)]


def free_parameters(config: Config, parts) -> tuple[list[Parameter], list[tuple[str, tuple[float, ...]]]]:
    """The free parameters of ``config`` ([tune.bounds], else ``default_keys`` with DEFAULT_SPAN
    around the design ``parts``) and the offered sample times (key, periods). ConfigError names
    the bound that is not valid: a key levtune cannot tune or this config's controller does not
    have, a bound the key itself would refuse, bounds not rising."""
    tune = config.tune if config.tune is not None else Tune()
    params: list[Parameter] = []
    choices: list[tuple[str, tuple[float, ...]]] = []
    given: dict[str, list[float | str] | None] = dict(tune.bounds) or {key: None for key in default_keys(config)}
    for key, bounds in given.items():
        where = f"tune.bounds.{key}"
        if key in SAMPLE_TIMES:
            if getattr(config, key.split(".")[0]) is None:
                raise ConfigError(f"this config has no [{key.split('.')[0]}] whose sample time could be chosen",
                                  key=where)
            if bounds is None or len(bounds) < 1:
                raise ConfigError("give the offered sample periods, e.g. [\"1 ms\", \"500 us\"]", key=where)
            periods = tuple(sorted({read_value(config, key, v, where) for v in bounds}, reverse=True))
            choices.append((key, periods))
            continue
        if key not in TUNABLE:
            valid = ", ".join([*TUNABLE, *SAMPLE_TIMES])
            raise ConfigError(f"levtune cannot tune {key!r}; tunable keys: {valid}", key=where)
        if not _section_has(config, key):
            raise ConfigError(f"this config's controller has no {key} (it applies to "
                              f"{TUNABLE[key].replace('any', '[' + key.split('.')[0] + ']')})", key=where)
        start = design_value(config, key, parts)
        if bounds is None:
            below, above = DEFAULT_SPAN.get(key, (3.0, 3.0))
            low = KC_FLOOR if below is None else start / float(below)
            high = start * above
            low, high = read_value(config, key, low, where), read_value(config, key, high, where)
        else:
            if len(bounds) != 2:
                raise ConfigError(f"give [low, high], got {len(bounds)} value(s)", key=where)
            low, high = (read_value(config, key, v, where) for v in bounds)
            if not low < high:
                raise ConfigError(f"the bounds must rise: low {low:g} is not below high {high:g}", key=where)
            if low <= 0:
                raise ConfigError(f"bounds must be positive (the search moves by factors), got {low:g}", key=where)
        params.append(Parameter(key, low, high, float(np.clip(start, low, high))))
    if not params and not choices:
        raise ConfigError("nothing to tune: [tune.bounds] names no key", key="tune.bounds")
    return params, choices


def sample_time_options(choices) -> list[dict[str, float]]:
    """Every combination of the offered sample times (one dict of key -> period each; [{}]
    without choices), fastest last."""
    keys = [k for k, _ in choices]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in choices))] or [{}]


def with_values(config: Config, values: dict[str, float]) -> Config:
    """``config`` with the keys of ``values`` set (already valid SI values: no validation)."""
    sections: dict[str, dict[str, float]] = {}
    for key, value in values.items():
        section, field = key.split(".")
        sections.setdefault(section, {})[field] = float(value)
    update = {name: getattr(config, name).model_copy(update=fields) for name, fields in sections.items()}
    return config.model_copy(update=update)


def point_values(params: list[Parameter], x) -> dict[str, float]:
    """The keys' values at search point x (unit box)."""
    return {p.key: float(p.value(u)) for p, u in zip(params, x)}
