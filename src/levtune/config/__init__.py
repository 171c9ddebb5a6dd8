"""The actuator config: pydantic models of the TOML schema and ``load_config(path)``.

Values are SI numbers; any scalar may also be a string with a unit ("389 uH"), converted once here
to the field's SI unit with its dimension checked (pint, imported only for such strings).
Unknown keys are refused. Rules within a section live in its model's validators, rules across
sections in ``consistency_problems``; physics checks that need the design (stability) live in
the design pipeline. The sections are defined in the modules of this package (actuator, loops,
firmware, requirements); everything is importable from here.
"""

# (no postponed annotations: pydantic takes the field types as objects, not strings to evaluate)

import re
import sys
import tomllib
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import Field, ValidationError, create_model, model_validator

from levtune.config.actuator import (
    ACTUATOR_MODELS,
    Actuator,
    CCore,
    Coil,
    Drive,
    Inductance,
    Linearized,
    Magnet,
)
from levtune.config.echo import shown
from levtune.config.envelope import Envelope, Tolerances, envelope_problems
from levtune.config.excitation import Excitation, excitation_problems
from levtune.config.fields import SI, Positive, Quantity, Section
from levtune.config.firmware import CurrentSensor, Export, GapSensor, Sensors
from levtune.config.loops import DOB, CurrentLoop, GapLoop, Observer, ZeroCurrent, ZeroPower, timing_problems
from levtune.config.messages import meant_hint, needs, several, translate
from levtune.config.requirements import Requirements
from levtune.config.schedule import Schedule, schedule_problems
from levtune.config.sensorless import Sensorless, SensorlessInverse, sensorless_problems
from levtune.config.simulate import Scenario, Simulate, scenario_problems
from levtune.config.tune import Tune
from levtune.errors import ConfigError

__all__ = [
    "Actuator", "CCore", "Coil", "Config", "CurrentLoop", "CurrentSensor", "DOB", "Drive",
    "Envelope", "Excitation", "Environment", "Export", "GapLoop", "GapSensor", "Inductance", "Linearized", "Magnet",
    "Observer", "Quantity", "Requirements", "Scenario", "Schedule", "Sensorless", "SensorlessInverse", "Sensors",
    "Simulate", "Tolerances", "Tune", "ZeroCurrent", "ZeroPower",
    "consistency_problems", "dump", "json_schema", "load_config", "parse_config", "reference_markdown",
    "required",
]


class Environment(Section):
    """[environment]."""

    gravity: Annotated[float, SI("m/s^2", **Positive)] = Field(9.80665, description="g [m/s^2]")


class Config(Section):
    """A levtune actuator config."""

    actuator: Actuator
    drive: Drive
    current_loop: CurrentLoop | None = None
    gap_loop: GapLoop | None = None
    zero_current: ZeroCurrent | None = None
    zero_power: ZeroPower | None = None
    observer: Observer | None = None
    dob: DOB | None = None
    environment: Environment = Environment()
    requirements: Requirements | None = None
    sensors: Sensors | None = None
    export: Export | None = None
    envelope: Envelope | None = None
    sensorless: Sensorless | None = None
    simulate: Simulate | None = None
    tune: Tune | None = None
    excitation: Excitation | None = None
    schedule: Schedule | None = None

    @model_validator(mode="after")
    def _one_gap_sample_time(self) -> "Config":
        """From the config boundary on, the gap loop's sample time is exactly an integer number
        of current-loop samples when the two agree to 1e-9 (e.g. 150e-6 against 3 x 50e-6,
        which is 1.5000000000000001e-04), so every block of the sampled loop runs at one period."""
        gap, cur = self.gap_loop, self.current_loop
        if gap is not None and cur is not None:
            ratio = gap.sample_time / cur.sample_time
            m = round(ratio)
            if m >= 1 and abs(ratio - m) <= 1e-9 * m and gap.sample_time != m * cur.sample_time:
                return self.model_copy(update={"gap_loop": gap.model_copy(update={"sample_time": m * cur.sample_time})})
        return self

    @property
    def oversampling(self) -> int:
        """Current-loop samples per gap-loop sample [-] (1 without a separate current loop)."""
        if self.gap_loop is None or self.current_loop is None:
            return 1
        return round(self.gap_loop.sample_time / self.current_loop.sample_time)


_T = TypeVar("_T")


def required(value: _T | None, key: str) -> _T:
    """``value``, the optional section or key ``key`` that the design at hand reads.

    A config from ``parse_config`` has it wherever the design reads it (``consistency_problems``
    refuses the config otherwise, with the reason); a Config built some other way gets this
    ConfigError naming the key, not an AttributeError on None."""
    if value is None:
        raise ConfigError(f"{key} is needed by this design but not given", key=key)
    return value


# ---------------------------------------------------------------------------------------------
# Loading and error translation


def load_config(path: str | Path) -> Config:
    """Read, parse and validate a TOML config; every user mistake raises ConfigError (a regular
    file of at most files.CONFIG_SIZE_LIMIT bytes, see files.read_text)."""
    from levtune.files import CONFIG_SIZE_LIMIT, read_text

    return parse_config(read_text(path, limit=CONFIG_SIZE_LIMIT), file=str(path))


MAX_KEY_PARTS = 32
"""A dotted key or table header has at most this many parts (levtune's keys have 3): tomllib
takes time quadratic in it (a 100 000-part [a.a.a...] header ran for minutes)."""

_KEY_PART = r"""(?:(?<![\w-])[\w-]++|"[^"\\\n]*+"|'[^'\n]*+')"""
_LONG_KEY = re.compile(rf"{_KEY_PART}(?:[ \t]*+\.[ \t]*+{_KEY_PART}){{{MAX_KEY_PARTS}}}")
_LONG_INTEGER = re.compile(r"(?<![\w.])[+-]?\d(?:_?\d){4000,}")


def parse_config(text: str, *, file: str = "<config>") -> Config:
    """Parse TOML text into a validated Config (see load_config). A leading byte-order mark is
    dropped; a text over files.CONFIG_SIZE_LIMIT, an integer of more digits than Python converts,
    nesting deeper than the parser's stack and keys of more than MAX_KEY_PARTS parts are
    ConfigErrors naming the file (and the line where it is known), never another exception."""
    from levtune.files import CONFIG_SIZE_LIMIT, UTF8_BOM

    text = text.removeprefix(UTF8_BOM)
    if len(text) > CONFIG_SIZE_LIMIT or len(text) * 4 > CONFIG_SIZE_LIMIT and (
            len(text.encode("utf-8", "surrogatepass")) > CONFIG_SIZE_LIMIT):
        raise ConfigError(f"is larger than {CONFIG_SIZE_LIMIT >> 20} MiB, the most levtune reads "
                          "from a config", file=file)
    return _validated(_toml(text, file), file)


def with_actuator(config_text: str, plant_text: str, *, file: str = "<config>", plant_file: str = "<plant>") -> Config:
    """The config of ``config_text`` with the [actuator] table (and its sub-tables) of
    ``plant_text`` in place of its own: another actuator under the same loop sections (the rig
    of ``levtune simulate --excite --plant``). The plant file's other tables are ignored; a
    mistake in its actuator is a ConfigError naming ``plant_file``."""
    data = _toml(config_text.removeprefix("\ufeff"), file)
    plant = _toml(plant_text.removeprefix("\ufeff"), plant_file)
    if not isinstance(plant.get("actuator"), dict):
        raise ConfigError("has no [actuator] table to run in place of the config's", file=plant_file, key="actuator")
    data["actuator"] = plant["actuator"]
    return _validated(data, plant_file)


def _validated(data: dict[str, Any], file: str) -> Config:
    """The Config of the TOML data ``data`` of ``file``, checked (ConfigError naming the file)."""
    try:
        config = _validate(data)
    except ValidationError as exc:
        raise translate(exc, file, Config) from None
    except RecursionError:
        raise ConfigError("values are nested too deeply to be checked; levtune's values are "
                          "numbers, strings and short arrays", file=file) from None
    problems = list(consistency_problems(config))
    if problems:
        raise several(problems, file)
    return config


_SECTIONS_MODELS: dict[frozenset[str], tuple[type["Config"], tuple[str, ...]]] = {}
"""The validating model of each set of top-level keys given, with the optional sections it types
None (see ``_validate``)."""


def _validate(data: dict[str, Any]) -> Config:
    """``Config.model_validate(data)``, its validator built for the sections ``data`` gives.

    Config's validator holds every section's (about 25 ms to build, once a process, before the
    first config is read); a config gives a few of the optional sections. Until the whole model
    has been built, the first config's keys are validated by a subclass in which each optional
    section it leaves out is typed None (its value, as in Config, since it is not given): the
    same sections' validators, the same errors (an unknown top-level key goes to Config itself,
    for its hints), half the build. The result is the Config of those values (``model_construct``
    of what the subclass validated: a Config, equal to and pickled as the one Config.model_validate
    gives). A config with other sections after that is validated by Config."""
    if Config.__pydantic_complete__ or not (isinstance(data, dict) and data.keys() <= Config.model_fields.keys()):
        return Config.model_validate(data)
    given = frozenset(data)
    if given not in _SECTIONS_MODELS:
        if _SECTIONS_MODELS:
            return Config.model_validate(data)
        left_out = tuple(name for name, field in Config.model_fields.items()
                         if name not in given and not field.is_required() and field.default is None)
        model = create_model("Config", __base__=Config, __module__=__name__,
                             **{name: (None, None) for name in left_out})  # type: ignore[call-overload]
        _SECTIONS_MODELS[given] = model, left_out
    validated = _SECTIONS_MODELS[given][0].model_validate(data)
    return Config.model_construct(validated.model_fields_set, **dict(validated))


def dump(config: Config, **options: Any) -> dict[str, Any]:
    """``config.model_dump(**options)``: until Config's serializer is built, by that of the model
    that validated the config (``_validate``) when the config leaves out the same sections (the
    same values and defaults, so the same dump)."""
    if not Config.__pydantic_complete__:
        model, left_out = _SECTIONS_MODELS.get(frozenset(config.model_fields_set), (None, ()))
        if model is not None and all(getattr(config, name) is None for name in left_out):
            return model.model_construct(config.model_fields_set, **dict(config)).model_dump(**options)
    return config.model_dump(**options)


def _line(text: str, match: re.Match[str] | None) -> str:
    return f" (line {text.count(chr(10), 0, match.start()) + 1})" if match is not None else ""


def _toml(text: str, file: str) -> dict[str, Any]:
    """``tomllib.loads(text)``; every failure of it a ConfigError naming the file."""
    long_key = _LONG_KEY.search(text)
    if long_key is not None:
        raise ConfigError(f"a dotted key or table header of more than {MAX_KEY_PARTS} parts"
                          f"{_line(text, long_key)}; levtune's keys are at most 3 deep, e.g. "
                          "[actuator.coil]", file=file)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        if len(message) > 200:
            message = message[:200] + "..."
        raise ConfigError(f"TOML syntax error: {message}", file=file) from None
    except ValueError as exc:  # an integer of more digits than int() converts
        limit = sys.get_int_max_str_digits()
        if "integer string conversion" not in str(exc):
            raise ConfigError(f"TOML value error: {shown(str(exc))}", file=file) from None
        where = _line(text, _LONG_INTEGER.search(text))
        raise ConfigError(f"an integer of more than {limit} digits{where}; write such a number as "
                          "a float (e.g. 1e4300) or, better, the value itself", file=file) from None
    except RecursionError:
        raise ConfigError("arrays or inline tables nested too deeply for the TOML parser (about 1000 "
                          "levels); levtune's values nest at most 2 deep, e.g. points = [[1e-3, "
                          "0.05], ...]", file=file) from None
    except MemoryError:
        raise ConfigError("too large or too deeply nested to parse", file=file) from None


def consistency_problems(config: Config):
    """Cross-section rules, each as (key, message)."""
    a = config.actuator
    low, high = a.gap_range
    if not low <= a.gap <= high:
        yield "actuator.gap", f"gap {a.gap:g} m lies outside gap_range [{low:g}, {high:g}] m" + _gap_hint(a)
    yield from _controller_problems(config)
    if config.gap_loop is not None and config.current_loop is not None:
        ratio = config.gap_loop.sample_time / config.current_loop.sample_time
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            yield "gap_loop.sample_time", (
                f"{config.gap_loop.sample_time:g} s must be an integer multiple (>= 1) of "
                f"current_loop.sample_time ({config.current_loop.sample_time:g} s)"
            )
    yield from timing_problems(config)
    yield from _model_section_problems(a)
    if a.model == "hybrid-circuit":
        if a.magnet is None:
            yield "actuator.magnet", ('model "hybrid-circuit" needs an [actuator.magnet] section: it needs '
                                      f"{needs(Magnet, 'actuator.magnet')}")
        for name in ("turns", "inductance"):
            if getattr(a.coil, name) is None:
                yield f"actuator.coil.{name}", f'model "hybrid-circuit" needs actuator.coil.{name}'
    yield from sensorless_problems(config)
    if config.simulate is not None:
        yield from scenario_problems(config.simulate.scenario, a)
    r = config.requirements
    if r is not None and r.step_gap == 0:
        yield "requirements.step_gap", "must not be 0: give the gap step to simulate, e.g. \"0.1 mm\""
    yield from envelope_problems(config)
    yield from excitation_problems(config)
    yield from schedule_problems(config)


_SECTIONS: dict[str, type[Section]] = {"magnet": Magnet, "inductance": Inductance, "c_core": CCore, "linearized": Linearized}
"""The model of each [actuator.*] section of ACTUATOR_MODELS."""


def _gap_hint(a: Actuator) -> str:
    """The unit the gap, or else the gap range, was likely meant in (gap = 2 for 2 mm)."""
    from levtune.config.units import to_si

    low, high = a.gap_range
    hint = meant_hint("gap", a.gap, "m", lambda gap: low <= gap <= high)
    if hint:
        return hint
    for prefixed in ("mm", "um"):
        scaled_low, scaled_high = (to_si(f"{bound:g} {prefixed}", "m") for bound in (low, high))
        if scaled_low <= a.gap <= scaled_high:
            return (f'; if gap_range is in {prefixed}, write gap_range = ["{low:g} {prefixed}", '
                    f'"{high:g} {prefixed}"]')
    return ""


def _model_section_problems(a: Actuator):
    """Exactly the [actuator.*] section that ``model`` reads (ACTUATOR_MODELS), none of the others."""
    needed = ACTUATOR_MODELS[a.model]
    for model, section in ACTUATOR_MODELS.items():
        if section != needed and getattr(a, section) is not None:
            yield f"actuator.{section}", (
                f'[actuator.{section}] describes model "{model}", but model = "{a.model}" reads '
                f"[actuator.{needed}]; remove it or change actuator.model"
            )
    if a.model != "hybrid-circuit" and getattr(a, needed) is None:
        yield f"actuator.{needed}", (f'model "{a.model}" needs an [actuator.{needed}] section: it needs '
                                     f"{needs(_SECTIONS[needed], f'actuator.{needed}')}")
    if a.model != "hybrid-circuit" and a.coil.inductance is not None:
        source = "L(x0) of the profile" if a.model != "linearized" else "actuator.linearized.inductance"
        yield "actuator.coil.inductance", (
            f'model "{a.model}" takes the inductance from {source}; remove actuator.coil.inductance'
        )
    if a.model == "c-core" and a.coil.turns is None:
        yield "actuator.coil.turns", 'model "c-core" needs actuator.coil.turns (N of Eq. 2.6)'
    if a.model == "inductance-profile" and a.inductance is not None and a.inductance.points is not None:
        if len(a.inductance.points) < 3:
            yield "actuator.inductance.points", (
                f"{len(a.inductance.points)} point(s) cannot fix the 3 parameters p1, p2, q1 of "
                "L(x) = (p1 x + p2)/(x + q1); give at least 3"
            )


_PID_ONLY = ("kc", "tn_over_tv", "derivative_filter_n", "derivative_on")


def _gammas_problem(key: str, gammas, order: int):
    if gammas is not None and len(gammas) != order - 1:
        names = ", ".join(f"gamma_{i}" for i in range(1, order))
        return key, (f"the order-{order} CDM polynomial has {order - 1} stability "
                     f"ind{'ices' if order > 2 else 'ex'} [{names}], got {len(gammas)}")
    return None


def _controller_problems(config: Config):
    """Which loop sections a design needs, and keys that only one method reads."""
    cur, gap, zp = config.current_loop, config.gap_loop, config.zero_power
    if zp is not None:
        if gap is not None:
            yield "gap_loop", ("[zero_power] (state-feedback-integral) is the whole controller: four "
                               "states, voltage output; remove [gap_loop]")
        if cur is not None:
            yield "current_loop", ("[zero_power] commands the coil voltage itself (centralised state "
                                   "feedback, no separate current loop); remove [current_loop]")
        if config.zero_current is not None:
            yield "zero_current", "use either [zero_current] (paper 000 Fig. 5) or [zero_power], not both"
        yield from filter(None, [_gammas_problem("zero_power.gammas", zp.gammas, 4)])
    elif gap is None:
        yield "gap_loop", (f"required section [gap_loop] is missing: it needs {needs(GapLoop, 'gap_loop')} "
                           f"(or give [zero_power] with {needs(ZeroPower, 'zero_power')})")
    if gap is not None:
        if gap.method == "oscillator-pid":
            if gap.kc is None:
                yield "gap_loop.kc", 'method "oscillator-pid" needs kc (c = kc k_x, the paper uses 2.5 to 4.5)'
            for name in ("tau", "gammas"):
                if getattr(gap, name) is not None:
                    yield f"gap_loop.{name}", f'{name} is read by the CDM methods only, not by "oscillator-pid"'
        else:
            if gap.tau is None:
                yield "gap_loop.tau", f'method "{gap.method}" needs tau, the CDM equivalent time constant [s]'
            for name in _PID_ONLY:
                if name in gap.model_fields_set:
                    yield f"gap_loop.{name}", f'{name} is read by "oscillator-pid" only, not by "{gap.method}"'
            yield from filter(None, [_gammas_problem("gap_loop.gammas", gap.gammas, 3)])
        if gap.method == "state-feedback" and cur is not None:
            yield "current_loop", ('gap_loop method "state-feedback" commands the coil voltage itself '
                                   "(centralised: the current is a fed-back state, thesis Sec. 3.2), so "
                                   "there is no separate current loop; remove [current_loop]")
        if gap.method != "state-feedback" and cur is None:
            yield "current_loop", (f'gap_loop method "{gap.method}" commands a current: it needs a '
                                   f"[current_loop] section with {needs(CurrentLoop, 'current_loop')}")
        if gap.method == "state-feedback" and config.zero_current is not None:
            yield "zero_current", ("[zero_current] shifts the set point of a current-commanding cascade; "
                                   'with "state-feedback" use [zero_power] instead')
    if cur is not None:
        if cur.method == "cdm":
            if cur.tau is None:
                yield "current_loop.tau", 'method "cdm" needs tau, the current loop\'s tau_c [s]'
            yield from filter(None, [_gammas_problem("current_loop.gammas", cur.gammas, 2)])
        else:
            for name in ("tau", "gammas"):
                if getattr(cur, name) is not None:
                    yield f"current_loop.{name}", f'{name} is read by method "cdm" only, not by "{cur.method}"'
    for name in ("observer", "dob"):
        section = getattr(config, name)
        if section is not None:
            yield from filter(None, [_gammas_problem(f"{name}.gammas", section.gammas, 2)])


def json_schema() -> dict:
    """JSON Schema of the config (for editors such as Even Better TOML)."""
    from levtune.config.reference import json_schema as build

    return build()


def reference_markdown() -> str:
    """The config reference as Markdown (see levtune.config.reference)."""
    from levtune.config.reference import reference_markdown as build

    return build()
