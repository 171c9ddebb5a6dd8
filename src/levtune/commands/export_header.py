"""``levtune export-header``: the C99 header of the controllers exactly as analysed, refused
(exit 2, unless --force) for a design that is unstable as run or fails a requirement of
``levtune check``."""

from __future__ import annotations

import os
from pathlib import Path

from levtune.commands.console import echo, warn
from levtune.errors import in_file


def run(config: Path, *, target: str | None, output: str | None, prefix: str | None,
        fixed: str | None, timer_clock: str | None, force: bool) -> None:
    from levtune.commands.check import export_failures
    from levtune.config import load_config
    from levtune.files import STDOUT, check_output_path
    from levtune.firmware import header

    cfg = load_config(config)
    example = f"{config.stem}.h"
    if output is not None:
        path = check_output_path(output, "--output", example=example, stdout=True, inputs=(config,))
    elif cfg.export is not None and cfg.export.file:  # relative to the config's folder, as written
        path = check_output_path(os.path.join(config.parent, cfg.export.file), "export.file",
                                 example=example, file=str(config), inputs=(config,))
    else:
        path = check_output_path(config.parent / header.header_filename(cfg, config), "--output",
                                 example=example)
    with in_file(config):
        settings = header.settings_for(cfg, target=target, prefix=prefix, fixed=fixed,
                                       timer_clock=timer_clock, force=force)
        d = header.design_for_export(cfg, force)
        failing = export_failures(cfg, str(config), d)
        from levtune.commands.schedule import render_header

        result = render_header(d, config_name=config.name, settings=settings, failing=failing)
    if output == STDOUT:
        echo(result.text, nl=False)
    else:
        changed = header.write_header(path, result.text)
        echo(f"{'wrote' if changed else 'unchanged'} {path}", err=True)
    for message in result.warnings:
        warn(message)
