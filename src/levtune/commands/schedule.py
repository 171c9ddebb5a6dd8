"""``levtune schedule``: the gain table of the config's [schedule], its frozen-point analysis at
every breakpoint and midpoint, and (unless --no-simulate) the runs while the gap moves, as
tables or JSON."""

from __future__ import annotations

import sys
from pathlib import Path

from levtune.errors import ConfigError


def load_schedule_config(path: Path):
    """The config with its [schedule] (ConfigError naming the section when it has none)."""
    from levtune.config import load_config

    config = load_config(path)
    if config.schedule is None:
        raise ConfigError("has no [schedule] section: give at least points and gap_range (see the config "
                          "reference and docs/scheduling.md)", file=str(path), key="schedule")
    return config


def run(config_path: Path, *, json: bool = False, simulate: bool = True, console=None) -> int:
    """Analyse (and simulate) the schedule and print it; the exit code (0)."""
    from levtune.report import schedule as report
    from levtune.schedule.analysis import analyse_schedule

    config = load_schedule_config(config_path)
    try:
        analysis = analyse_schedule(config)
        motion = None
        if simulate:
            from levtune.schedule.simulate import motion as run_motion

            motion = run_motion(analysis)
    except ConfigError as exc:
        raise exc.with_file(str(config_path)) from None
    if json:
        report.write_json(sys.stdout, analysis, motion)
    else:
        from levtune.commands.console import console as terminal

        report.print_report(console or terminal(), analysis, motion)
    return 0
