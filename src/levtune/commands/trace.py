"""``levtune trace``: levtune's float32 reference of one exported step function on an input
sequence, to compare with the firmware's own log."""

from __future__ import annotations

from pathlib import Path

from levtune.commands.console import echo
from levtune.errors import in_file


def run(config: Path, *, loop: str, input: Path | None, output: str | None) -> None:
    from levtune.config import load_config
    from levtune.files import STDOUT, check_output_path, read_text
    from levtune.firmware import controllers, header, reference

    from levtune.errors import ConfigError

    if (input is None) != (loop == "excitation"):
        raise ConfigError("--loop excitation takes no --input (the generator has no inputs)" if input is not None
                          else f"--loop {loop} needs --input IN.csv", key="--input")
    inputs = (config,) if input is None else (config, input)
    output_path = None if output is None else check_output_path(output, "--output", example="trace.csv",
                                                                 stdout=True, inputs=inputs)
    cfg = load_config(config)
    if input is None:
        from levtune.firmware import excitation

        with in_file(config):
            csv_text = excitation.trace_csv(cfg)
    elif loop == "sensorless":
        from levtune.firmware import sensorless

        with in_file(config):
            plan = sensorless.plan(cfg)
        columns = sensorless.parse_trace_csv(read_text(input), str(input))
        with in_file(input):
            result = sensorless.trace(plan, columns)
    elif cfg.schedule is not None and loop in ("gap", "current"):
        from levtune.schedule import controller as scheduled
        from levtune.schedule.simulate import scheduled_controller

        with in_file(config):
            sched = scheduled_controller(cfg)
        columns = reference.parse_trace_csv(read_text(input), scheduled.trace_block(sched, loop), str(input))
        result = scheduled.trace(sched, loop, columns, cfg.drive.dc_link)
    else:
        with in_file(config):
            block = controllers.block_for_loop(header.design_for_export(cfg), loop)
        columns = reference.parse_trace_csv(read_text(input), block, str(input))
        result = reference.trace(block, columns, cfg.drive.dc_link)
    if input is not None:
        csv_text = reference.format_trace_csv(columns, result)
    if output_path is None or output == STDOUT:
        echo(csv_text, nl=False)
    else:
        from levtune.files import write_atomic

        write_atomic(output_path, csv_text)
        echo(f"wrote {output_path}", err=True)
