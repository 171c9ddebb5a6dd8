"""``levtune identify``: the plant parameters behind a measured sensitivity or loop gain
(``commissioning.identify``), the controllers held as designed; tables or JSON, and with -o the
config with the identified values that it has keys for (comments kept, ``config.edit``)."""

from __future__ import annotations

from pathlib import Path

from levtune.commands.console import console, echo, note
from levtune.errors import ConfigError, in_file

CONFIG_KEYS = {"mass": ("actuator.mass",), "inductance": ("actuator.coil.inductance",),
               "resistance": ("actuator.coil.resistance",), "k_i": ("actuator.linearized.k_i",),
               "k_x": ("actuator.linearized.k_x",)}
"""Where -o writes an identified value: only a key the config already sets (k_i and k_x are
config values only in a "linearized" actuator; elsewhere the magnetic circuit derives them). The
gap delay (sensors.gap.delay takes whole samples only) and the sensor gain factors are reported,
not written."""


def _has(data: dict, dotted: str) -> bool:
    node = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def run(config: Path, measured: Path, *, what: str, free: str | None, output: str | None, json: bool,
        min_coherence: float) -> None:
    import tomllib

    import numpy as np

    from levtune.commissioning.frf_data import read_frf
    from levtune.commissioning.identify import free_parameters, identify
    from levtune.config import load_config
    from levtune.files import check_outputs, read_text, write_atomic
    from levtune.pipeline.run import design

    names = free_parameters(free)
    if not 0.0 <= min_coherence <= 1.0:
        raise ConfigError(f"{min_coherence:g} must lie in [0, 1]", key="--min-coherence")
    (out_path,) = check_outputs((output, "--output", "identified.toml"), inputs=(config, measured))
    data = read_frf(measured)
    text = read_text(config)
    cfg = load_config(config)
    weight = None
    if data.coherence is not None and min_coherence > 0:
        weight = np.minimum(1.0, data.coherence / min_coherence)
    with in_file(config):
        result = identify(design(cfg, reference_models=False), data, what, names, weight)
    written, skipped = {}, []
    present = tomllib.loads(text)
    for e in result.estimates:
        key = next((k for k in CONFIG_KEYS.get(e.name, ()) if _has(present, k)), None)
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

        write_atomic(out_path, with_values(text, written, f"identified by levtune identify from {measured.name}"))
        echo(f"wrote {out_path}", err=True)
        if skipped:
            note(f"not written to {out_path}: {', '.join(skipped)} (no config key of this config sets them; "
                 "see the table)")
