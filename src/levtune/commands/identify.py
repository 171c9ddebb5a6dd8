"""``levtune identify``: the plant parameters behind a measured frequency response (sensitivity,
loop gain, plant, current loop: ``commissioning.identify``) or a logged time response (``--log``:
``commissioning.log_identify``), the controllers held as designed; tables or JSON, and with -o the
config with the identified values (comments kept, ``config.edit``; k_i and k_x of a magnetic
circuit as [actuator.linearized], ``linearized_corrections``)."""

from __future__ import annotations

from pathlib import Path

from levtune.commands.console import console, echo, note
from levtune.errors import ConfigError, in_file

CONFIG_KEYS = {"mass": ("actuator.mass",), "inductance": ("actuator.coil.inductance", "actuator.linearized.inductance"),
               "resistance": ("actuator.coil.resistance",), "k_i": ("actuator.linearized.k_i",),
               "k_x": ("actuator.linearized.k_x",)}
"""Where -o writes an identified value: only a key the config already sets. k_i and k_x are
config values only in a "linearized" actuator; where a magnetic circuit derives them, -o writes
the actuator as [actuator.linearized] (``linearized_corrections``). The gap delay
(sensors.gap.delay takes whole samples only) and the sensor gain factors are reported, not
written."""
COEFFICIENTS = ("k_i", "k_x")


def linearized_corrections(text: str, design, result, note: str) -> str | None:
    """The config text with its magnetic circuit replaced by the identified linearised
    coefficients (``config.edit.as_linearized``), where k_i or k_x was identified on an actuator
    whose circuit derives them; None otherwise.

    Why this form: the loop sees k_i, k_x and L0 only; the circuit has no pair of keys that moves
    k_i and k_x independently without also moving the operating point (remanence, magnet
    thickness and turns each change both, and the zero-current gap), so a corrected circuit would
    be one of many fits, not a measurement. The linearised block states what was measured; the
    circuit's values stay in the file as comments."""
    from levtune.config.edit import as_linearized, magnet_current

    found = {e.name: e.value for e in result.estimates}
    op = design.operating_point
    if design.config.actuator.model == "linearized" or not set(COEFFICIENTS) & set(found):
        return None
    k_i, k_x = found.get("k_i", op.k_i), found.get("k_x", op.k_x)
    outer = design.config.zero_current is not None or design.config.zero_power is not None
    weight = op.weight * found.get("mass", op.mass) / op.mass  # the identified mass's, where identified
    magnet = magnet_current(weight, k_i, op.bias_current) if outer else 0.0
    return as_linearized(text, k_i, k_x, found.get("inductance", op.inductance), magnet, note)


def _has(data: dict, dotted: str) -> bool:
    node = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def log_free(text: str | None) -> tuple[str, ...]:
    """``--free`` of a log fit: the names known (``identify.free_parameters``) and each one a log
    determines (``log_identify.LOG_PARAMETERS``)."""
    from levtune.commissioning.identify import free_parameters
    from levtune.commissioning.log_identify import LOG_PARAMETERS

    names = free_parameters(text)
    for name in names:
        if name not in LOG_PARAMETERS:
            raise ConfigError(f"a log fit does not determine {name!r} (a sensor gain factor); it fits "
                              f"{', '.join(LOG_PARAMETERS)}", key="--free")
    return names


def run(config: Path, measured: Path, *, what: str | None, free: str | None, output: str | None, json: bool,
        min_coherence: float, log: bool = False) -> None:
    import tomllib

    import numpy as np

    from levtune.commissioning.frf_data import FRFData, read_frf
    from levtune.commissioning.identify import free_parameters, identify
    from levtune.config import load_config
    from levtune.files import check_outputs, read_text, write_atomic
    from levtune.pipeline.run import design

    if log and what is not None:
        raise ConfigError("a log is a time response: give --log or --what, not both", key="--what")
    if not log and what is None:
        raise ConfigError("what was measured: sensitivity, loop, plant or current-loop (or --log for a logged time "
                          "response)", key="--what")
    names = free_parameters(free, what) if what is not None else log_free(free)
    if not 0.0 <= min_coherence <= 1.0:
        raise ConfigError(f"{min_coherence:g} must lie in [0, 1]", key="--min-coherence")
    (out_path,) = check_outputs((output, "--output", "identified.toml"), inputs=(config, measured))
    from levtune.commissioning.log_data import LogData, read_log

    data: LogData | FRFData = read_log(measured) if log else read_frf(measured)
    text = read_text(config)
    cfg = load_config(config)
    with in_file(config):
        d = design(cfg, reference_models=False)
        if isinstance(data, LogData):
            from levtune.commissioning.log_identify import identify_log

            result = identify_log(d, data, names)
        else:
            assert what is not None
            weight = None
            if data.coherence is not None and min_coherence > 0:
                weight = np.minimum(1.0, data.coherence / min_coherence)
            result = identify(d, data, what, names, weight)
    written, skipped = {}, []
    note_text = f"identified by levtune identify from {measured.name}"
    converted = linearized_corrections(text, d, result, note_text)
    base = text if converted is None else converted
    present = tomllib.loads(base)
    for e in result.estimates:
        key = next((k for k in CONFIG_KEYS.get(e.name, ()) if _has(present, k)), None)
        if converted is not None and e.name in COEFFICIENTS + ("inductance",):
            written[f"actuator.linearized.{e.name}"] = e.value  # written by as_linearized
            continue
        if key is None:
            skipped.append(e.name)
        else:
            written[key] = e.value
    from levtune.report import identify as report

    if json:
        import json as json_module

        echo(json_module.dumps(report.as_json(data, result, written, skipped), indent=2, allow_nan=False))
    else:
        report.print_report(console(), data, result)
    if out_path is not None:
        from levtune.config.edit import with_values

        rest = {k: v for k, v in written.items() if converted is None or not k.startswith("actuator.linearized.")}
        write_atomic(out_path, with_values(base, rest, note_text))
        echo(f"wrote {out_path}", err=True)
        if skipped:
            note(f"not written to {out_path}: {', '.join(skipped)} (no config key of this config sets them; "
                 "see the table)")
