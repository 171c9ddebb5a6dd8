"""``levtune check --headers``: the committed C header of a config must be what
``levtune export-header`` writes with the options the header records."""

from __future__ import annotations

import os
from pathlib import Path

from levtune.commands.check_result import Result
from levtune.errors import ConfigError


def header_result(design, file: str, headers: Path, failing: tuple[tuple[str, str], ...] = ()) -> Result:
    """The committed header ``headers/<name>`` must equal what ``levtune export-header FILE``
    writes with the options it records: name = the file name of [export] file, else <config
    stem>.h; the text is header.render of the design (the same reference_models=False design that
    header.render_header makes) with the settings of the committed header's options line
    (``settings.recorded_settings``: the target, fixed-point format, prefix, timer clock and
    --force it was exported with), else, for a missing header or one without that line, the
    config's [export] settings. The fix it suggests is the export-header call with those options.
    ``failing``: the requirements the config fails (``failing_requirements``); a header that was
    not forced cannot be what export-header writes then, and a forced one records them."""
    import difflib

    from levtune.files import check_name
    from levtune.firmware import header as hdr
    from levtune.firmware.settings import options_text, recorded_settings

    config, source = design.config, Path(file)
    name = hdr.header_filename(config, source)
    if config.export is not None and config.export.file:  # what export-header would refuse
        check_name(name, "export.file", example=f"{source.stem}.h", file=file)
    path = headers / Path(name).name
    shown, name = str(path), path.name
    actual = None
    if os.path.isfile(path):  # False, never an OSError
        try:
            actual = path.read_bytes().decode("utf-8", errors="replace")
        except OSError as exc:
            raise ConfigError(f"cannot read the committed header {shown} ({exc.strerror})", key="--headers") from None
    recorded = recorded_settings(actual) if actual is not None else None
    settings = recorded or hdr.settings_for(config)
    options = f" {options_text(settings, settings.force)}" if recorded else ""
    fix = f"run levtune export-header {file}{options} -o {shown}"
    if failing and not settings.force:
        keys = ", ".join(key for key, _ in failing)
        return Result("header", "header", "fail", shown if actual is not None else None, name, "", "equal", False,
                      f"header {shown}: levtune export-header {file}{options} refuses this config, which fails "
                      f"{keys}; meet the requirements, or export with --force (the header records it)", shown, 1)
    from levtune.commands.schedule import render_header

    expected = render_header(design, config_name=source.name, settings=settings, failing=failing).text
    if actual is None:
        return Result("header", "header", "fail", None, name, "", "equal", False,
                      f"header {shown} is missing; {fix}", shown, 1)
    if actual == expected:
        return Result("header", "header", "pass", shown, name, "", "equal", False,
                      f"header {shown} is up to date", shown, 1)
    old, new = actual.splitlines(keepends=True), expected.splitlines(keepends=True)
    diff = "".join(difflib.unified_diff(old, new, f"{shown} (committed)", f"{shown} (from {file})"))
    first = next((i for i, (a, b) in enumerate(zip(old, new)) if a != b), min(len(old), len(new)))
    return Result("header", "header", "fail", shown, name, "", "equal", False,
                  f"header {shown} differs from the one {file} generates; {fix}", shown, first + 1, diff)
