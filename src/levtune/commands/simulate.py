"""``levtune simulate``: the loop as it runs, on the nonlinear plant, for the config's scenarios
or those given on the command line. Pure apart from nothing: it returns results; the
CLI renders them with ``report.simulate``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from levtune.errors import ConfigError
from levtune.commands.options import cli_value
from levtune.commands.outputs import data_and_plot
from levtune.simulation.requirements import (  # noqa: F401  (check and the tests read them here too)
    REQUIREMENTS,
    StepCurrent,
    requirement_findings,
)
from levtune.simulation.requirements import step_current as plain_step_current


@dataclass(frozen=True)
class Run:
    """One simulated scenario: its sampled inputs (scenarios.Inputs), the traces and metrics."""

    inputs: Any
    traces: Any
    metrics: Any
    scenario: Any = None


@dataclass(frozen=True)
class Result:
    """``levtune simulate`` of one config: the design, its plant table, the runs, notes for the
    user, and (with --monte-carlo) the batch."""

    design: Any
    table: Any
    runs: tuple[Run, ...]
    options: Any
    notes: tuple[str, ...] = ()
    batch: Any = None
    extra: dict = field(default_factory=dict)


def cli_scenarios(step=None, ramp=None, payload=None, force=None, lift_off=False, duration=None) -> list:
    """The scenarios given as options (each a config.Scenario; ConfigError naming the option)."""
    from pydantic import ValidationError

    from levtune.config import Scenario

    given = []
    if step is not None:
        given.append(("--step", {"kind": "step", "step": step}))
    if ramp is not None:
        given.append(("--ramp", {"kind": "ramp", "start": ramp[0], "end": ramp[1], "rate": ramp[2]}))
    if payload is not None:
        given.append(("--payload", {"kind": "payload", "mass": payload[0], "at": payload[1]}))
    if force is not None:
        given.append(("--force", {"kind": "force", "force": force[0], "at": force[1]}))
    if lift_off:
        given.append(("--lift-off", {"kind": "lift-off"}))
    out = []
    for option, data in given:
        if duration is not None:
            data["duration"] = duration
        data = {k: cli_value(v) for k, v in data.items()}
        try:
            out.append((option, Scenario.model_validate(data)))
        except ValidationError as exc:
            first = exc.errors(include_url=False)[0]
            message = first["msg"].removeprefix("Value error, ")
            error = first.get("ctx", {}).get("error")
            key = getattr(error, "key", None) or ".".join(str(p) for p in first["loc"])
            where = "--duration" if key == "duration" else option
            raise ConfigError(f"{key}: {message}" if key else message, key=where) from None
    if duration is not None and not given:
        raise ConfigError("needs a scenario option (--step, --ramp, --payload, --force or --lift-off)",
                          key="--duration")
    return out


def scenarios_of(config, given, resistance_step=None) -> list:
    """(key, Scenario) pairs to run: those given on the command line, else [[simulate.scenario]],
    else the default 0.1 mm step (config.requirements.DEFAULT_STEP_GAP; a release from equilibrium
    for the zero-power loop); each with the
    command line's --resistance-step (dR, at) where given."""
    from levtune.config import Scenario
    from levtune.config.requirements import DEFAULT_STEP_GAP
    from levtune.config.simulate import scenario_problems

    if given:
        for option, s in given:
            for _, message in scenario_problems([s], config.actuator):
                raise ConfigError(message, key=option)
        out = list(given)
    elif config.simulate is not None and config.simulate.scenario:
        out = [(f"simulate.scenario.{n}", s) for n, s in enumerate(config.simulate.scenario)]
    else:
        out = [("--step", Scenario(kind="step", step=DEFAULT_STEP_GAP))]
    if resistance_step is None:
        return out
    return [("--resistance-step", _with_drift(s, resistance_step)) for _, s in out]


def _with_drift(scenario, resistance_step):
    """``scenario`` with resistance_step = (dR, at) from the command line (ConfigError naming it)."""
    from pydantic import ValidationError

    from levtune.config import Scenario

    data = {**scenario.model_dump(exclude_none=True), "resistance_step": [cli_value(v) for v in resistance_step]}
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        raise ConfigError(first["msg"].removeprefix("Value error, "), key="--resistance-step") from None


def simulate(config, given=(), options=None, design=None, resistance_step=None, stages=None, table=None) -> Result:
    """Design ``config`` and run each scenario (see scenarios_of) on its nonlinear plant; stages:
    a :class:`Stages` progress bar (None: none); table: the plant run (plant_table.PlantTable;
    default the design's own), another actuator under the design's controllers."""
    from levtune.pipeline.run import design as run_design
    from levtune.simulation import engine, metrics, plant_table, scenarios

    options = options or engine.Options()
    d = design if design is not None else run_design(config, reference_models=False)
    table = plant_table.design_table(d) if table is None else table
    planned = [(scenario, scenarios.inputs(d, table, scenario, key))
               for key, scenario in scenarios_of(config, list(given), resistance_step)]
    scheduled = _scheduled(config, options)
    runs = []
    for scenario, inp in planned:
        progress = None if stages is None else stages.stage(
            f"simulating {inp.name}", inp.samples, engine.expected_seconds(d, table, inp, options))
        if scheduled is not None:
            from levtune.schedule.simulate import scheduled_run

            traces = scheduled_run(scheduled, d, table, inp, options, progress=progress)
        else:
            traces = engine.simulate(d, table, inp, options, progress=progress)
        runs.append(Run(inp, traces, metrics.measure(traces, inp), scenario))
    notes = tuple(table.notes)
    if scheduled is not None:
        s = config.schedule
        notes += (f"the scheduled controller runs ([schedule]: {len(scheduled.gaps)} breakpoints "
                  f"{scheduled.gaps[0] * 1e3:.4g} to {scheduled.gaps[-1] * 1e3:.4g} mm, {s.interpolation} in the "
                  f"{s.variable}); levtune schedule compares it with the fixed controllers",)
    op = d.operating_point
    if not op.is_equilibrium or abs(op.force - op.weight) > 1e-9 * op.weight:
        notes += (f"the operating point is not an exact force balance (F - m g = {op.force - op.weight:.3g} N at "
                  f"x0 = {op.gap * 1e3:.4g} mm, I_0 = {op.bias_current:.4g} A): the runs start there with the "
                  "controllers at rest, and the integrators take the difference up",)
    return Result(d, table, tuple(runs), options, notes + sensorless_notes(d, options))


def _scheduled(config, options):
    """The scheduled controller with a [schedule] (None without): it runs in Python floats (the
    engine's scalar path), not in the compiled kernel (ConfigError naming --engine)."""
    if config.schedule is None:
        return None
    if options.engine == "kernel":
        raise ConfigError("the scheduled controller runs in Python floats, not in the compiled kernel: use "
                          "--engine auto", key="--engine")
    from levtune.schedule.simulate import scheduled_controller

    return scheduled_controller(config)


def sensorless_notes(design, options) -> tuple[str, ...]:
    """What the controllers read as the gap with [sensorless]: the firmware estimator on the
    simulated ripple (--pwm switched), or the analysed model of the estimate (averaged)."""
    cfg = design.config
    if cfg.sensorless is None:
        return ()
    if options.pwm == "switched":
        return (f"the gap the controllers read is the firmware estimator's (levtune.firmware.sensorless, the "
                f"exported header's float32 plan) on the simulated current ripple sampled every "
                f"{cfg.sensorless.adc_sample_time:g} s, one PWM period late; it runs in Python floats, not in the "
                "compiled kernel",)
    from levtune.simulation.traces import sensors

    sigma = sensors(cfg, True, design.operating_point)[0].sigma
    loop = design.loop_parts
    age = (f"{loop.gap_age * loop.dt * 1e3:.4g} ms old (measured at the windows' centre, read one PWM period "
           "later)" if loop is not None and loop.gap_age is not None else "one PWM period late")
    return (f"averaged PWM has no ripple for the estimator to read: the gap the controllers read is the analysed "
            f"model of the estimate, the gap plus white noise sigma_x = {sigma * 1e6:.3g} um (the sensorless "
            f"budget), {age}; --pwm switched runs the estimator itself",)


PROGRESS_AFTER = 1.0
"""Seconds a stage (a scenario's run, the CSV) is expected to take above which a progress bar shows."""
CSV_SECONDS_PER_ROW = 2e-5
"""A conservative time to format and write one CSV row [s] (report.simulate.write_traces_csv)."""


class Stages:
    """A progress bar on stderr (rich, transient), started by the first stage expected to take
    more than PROGRESS_AFTER; only where stderr is a terminal unless ``show`` says otherwise.
    A context manager: the bar goes when the block ends."""

    def __init__(self, show: bool | None = None):
        import sys

        self.show = sys.stderr.isatty() if show is None else show
        self._bar: Any = None

    def stage(self, label: str, total: int, seconds: float):
        """A callback ``progress(done)`` for a stage of ``total`` steps expected to take ``seconds``
        (a task on the bar), or None when it is short or the bar is off."""
        if not self.show or seconds <= PROGRESS_AFTER:
            return None
        if self._bar is None:
            from rich.progress import Progress

            from levtune.commands.console import console

            self._bar = Progress(console=console(stderr=True), transient=True)
            self._bar.start()
        bar = self._bar
        task = bar.add_task(label, total=total)
        return lambda done: bar.update(task, completed=done)

    @property
    def tasks(self) -> list[tuple[str, float, float | None]]:
        """(label, done, total) of each stage on the bar now (none when it is not showing)."""
        return [] if self._bar is None else [(t.description, t.completed, t.total) for t in self._bar.tasks]

    def close(self) -> None:
        """Stop the bar (it leaves nothing on the terminal); later stages start a new one."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> "Stages":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def with_monte_carlo(result: Result, n: int, seed: int, progress: bool = False, scheduler: str | None = None) -> Result:
    """``result`` with a Monte Carlo batch of its first scenario over n variants of [envelope]
    (simulation.batch), a progress bar on stderr when ``progress`` and the batch is long, its
    chunks on the dask.distributed cluster at ``scheduler`` (default: in-process)."""
    from dataclasses import replace

    from levtune.simulation import batch

    d = result.design
    first, scenario = result.runs[0].inputs, result.runs[0].scenario
    if not progress or n < 50:
        found = batch.run(d, scenario, n, seed, result.options, key=first.key, requirements=d.config.requirements,
                          scheduler=scheduler)
        return replace(result, batch=found)
    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(f"Monte Carlo, {n} runs", total=n)
        found = batch.run(d, scenario, n, seed, result.options, key=first.key, requirements=d.config.requirements,
                          progress=lambda done, total: bar.update(task, completed=done, total=total),
                          scheduler=scheduler)
    return replace(result, batch=found)


def step_current(design, step_gap: float) -> StepCurrent:
    """simulation.requirements.step_current: the gap step of ``requirements.step_gap`` on the
    nonlinear plant as run; with [schedule] the scheduled controller runs it."""
    from levtune.simulation import engine

    scheduled = _scheduled(design.config, engine.Options(noise=False))
    if scheduled is None:
        return plain_step_current(design, step_gap)
    from levtune.schedule.simulate import scheduled_run

    return plain_step_current(design, step_gap, lambda table, inp: scheduled_run(
        scheduled, design, table, inp, engine.Options(noise=False)))


def check_decimate(decimate: int, csv_path) -> None:
    """ConfigError naming --decimate unless it is 1 or more and there is a --csv to thin."""
    if decimate < 1:
        raise ConfigError(f"{decimate}: give a whole number of samples, 1 (every sample) or more", key="--decimate")
    if decimate != 1 and csv_path is None:
        raise ConfigError("thins the CSV of the traces: give --csv FILE with it", key="--decimate")


def run(config_path, *, step=None, ramp=None, payload=None, force=None, lift_off=False, duration=None,
        resistance_step=None, pwm: str = "averaged", noise: bool = True, seed: int = 0, monte_carlo: int | None = None,
        json: bool = False, csv: str | None = None, decimate: int = 1, plot: str | None = None, engine: str = "auto",
        progress: bool | None = None, scheduler: str | None = None, fixed: bool = False) -> None:
    """``levtune simulate CONFIG``: run the scenarios (and a Monte Carlo batch, its chunks on the
    dask.distributed cluster at ``scheduler`` when given), print the metrics, write the traces
    (every ``decimate``-th sample) and the plot; a progress bar on stderr for the long stages
    (``progress``: None where stderr is a terminal, see :class:`Stages`). With [schedule] the
    scheduled controller runs, unless ``fixed`` (the config's own design)."""
    from levtune.chunks import check_scheduler
    from levtune.commands.console import console, echo, note
    from levtune.config import load_config
    from levtune.errors import in_file
    from levtune.files import all_or_none
    from levtune.report import simulate as out
    from levtune.simulation.traces import Options

    csv_path, plot_path = data_and_plot((csv, "--csv", "traces.csv"), plot, "simulate.png", inputs=(config_path,))
    if monte_carlo is not None and not 1 <= monte_carlo <= 100_000:
        raise ConfigError(f"{monte_carlo} runs: give 1 to 100000", key="--monte-carlo")
    check_decimate(decimate, csv_path)
    given = cli_scenarios(step, ramp, payload, force, lift_off, duration)
    scheduler = check_scheduler(scheduler) if monte_carlo is not None else None
    cfg = load_config(config_path)
    if fixed:
        cfg = cfg.model_copy(update={"schedule": None})
    if monte_carlo is not None and cfg.schedule is not None:
        raise ConfigError("--monte-carlo runs the variants with the fixed controllers of the design; a config "
                          "with [schedule] runs its scheduled controller one run at a time", key="--monte-carlo")
    options = Options(pwm=pwm, noise=noise, seed=seed, engine=engine)
    with Stages(progress) as stages:
        with in_file(config_path):
            result = simulate(cfg, given, options, resistance_step=resistance_step, stages=stages)
            if monte_carlo is not None:
                stages.close()  # the batch shows a bar of its own
                result = with_monte_carlo(result, monte_carlo, seed, progress=not json, scheduler=scheduler)
        with all_or_none():
            if csv_path is not None:
                from levtune.files import open_atomic

                rows = out.csv_rows(result, decimate)
                with open_atomic(csv_path) as handle:
                    out.write_traces_csv(handle, result, decimate,
                                         stages.stage("writing the CSV", rows, rows * CSV_SECONDS_PER_ROW))
            if plot_path is not None:
                out.plot(result, plot_path)
            stages.close()  # the bar gone before the results print
            if json:
                import json as json_module

                echo(json_module.dumps(out.result_json(result, config_path.name), indent=2, allow_nan=False))
            else:
                terminal = console()
                for table in out.summary_tables(result):
                    terminal.print(table)
    for path in (csv_path, plot_path):
        if path is not None:
            echo(f"wrote {path}", err=True)
    for message in result.notes:
        note(message)
