"""``levtune trace``: levtune's reference of one exported step function on an input sequence, to
compare with the firmware's own log: float32, or with ``--fixed`` (or [export] fixed) the exact
integer arithmetic of the fixed-point header, on the integers its step functions take."""

from __future__ import annotations

from pathlib import Path

from levtune.commands.console import echo
from levtune.errors import in_file


def run(config: Path, *, loop: str, input: Path | None, output: str | None, fixed: str | None = None) -> None:
    from levtune.config import load_config
    from levtune.files import STDOUT, check_output_path, read_text
    from levtune.firmware import controllers, fixedpoint, header, reference
    from levtune.schedule import fixedpoint as scheduled_fixed

    from levtune.errors import ConfigError

    if (input is None) != (loop == "excitation"):
        raise ConfigError("--loop excitation takes no --input (the generator has no inputs)" if input is not None
                          else f"--loop {loop} needs --input IN.csv", key="--input")
    inputs = (config,) if input is None else (config, input)
    output_path = None if output is None else check_output_path(output, "--output", example="trace.csv",
                                                                 stdout=True, inputs=inputs)
    cfg = load_config(config)
    with in_file(config):
        fmt = header.settings_for(cfg, fixed=fixed).fixed
    if fixed is not None and loop in ("sensorless", "excitation"):
        raise ConfigError(f"--loop {loop} traces the float32 plan only; leave out --fixed", key="--fixed")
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
    elif cfg.schedule is not None and loop in controllers.LOOPS:
        from levtune.schedule import controller as scheduled
        from levtune.schedule.simulate import scheduled_controller

        with in_file(config):
            sched = scheduled_controller(cfg)
            name = controllers.LOOPS[loop]
            if name not in sched.blocks:
                have = ", ".join(k for k, v in controllers.LOOPS.items() if v in sched.blocks)
                raise ConfigError(f"this schedule has no {loop} loop (it has: {have})", key="--loop")
            if fmt is not None and cfg.schedule.over == "settled-gap":
                from levtune.commands.schedule import check_settled

                check_settled(cfg, sched, header.settings_for(cfg, fixed=fixed))
            qs = None if fmt is None else scheduled_fixed.quantise(sched, cfg, fmt)
        bits = None if fmt is None else fixedpoint.FORMATS[fmt][0]
        columns = reference.parse_trace_csv(read_text(input), scheduled.trace_block(sched, name), str(input), bits)
        result = (scheduled.trace(sched, name, columns, cfg.drive.dc_link) if qs is None else
                  scheduled_fixed.trace(qs, name, columns))
    else:
        with in_file(config):
            d = header.design_for_export(cfg)
            block = controllers.block_for_loop(d, loop)
            quantised = None if fmt is None or loop in ("sensorless", "excitation") else fixedpoint.quantise(d, fmt)
        bits = None if quantised is None else fixedpoint.FORMATS[quantised.fmt][0]
        columns = reference.parse_trace_csv(read_text(input), block, str(input), bits)
        result = (reference.trace(block, columns, cfg.drive.dc_link) if quantised is None else
                  fixedpoint.trace(quantised, block.name, columns))
    if input is not None:
        csv_text = reference.format_trace_csv(columns, result)
    if output_path is None or output == STDOUT:
        echo(csv_text, nl=False)
    else:
        from levtune.files import write_atomic

        write_atomic(output_path, csv_text)
        echo(f"wrote {output_path}", err=True)
