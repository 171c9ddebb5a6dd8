"""The command-line shell: parse arguments, run the pipeline, render. Nothing else.

Heavy modules are imported inside the commands so that ``levtune --help`` stays fast.
"""

from __future__ import annotations

import copy
import functools
import os
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

class _FlagsWithoutType:
    """Help without a type placeholder for a flag: typer shows ``<bool>`` beside every boolean
    flag (--json, --help), as if it took a value."""

    def get_params(self, ctx):
        params = super().get_params(ctx)
        for param in params:
            if getattr(param, "is_flag", False) and param.metavar is None:
                param.metavar = ""
        return params


class _Group(_FlagsWithoutType, typer.core.TyperGroup):
    pass


class _Command(_FlagsWithoutType, typer.core.TyperCommand):
    pass


app = typer.Typer(
    cls=_Group,
    help="Controller tuning for magnetic levitation: current loop, air-gap PID, zero-current "
    "loop, closed-loop analysis as the MCU runs it.",
    invoke_without_command=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

CONFIG_ARG = typer.Argument(..., help="actuator config (TOML)", show_default=False)
PATH = "<path>"
"""Metavar of the output options: they are read as strings, so that the output check sees
"" and a trailing '/' (pathlib drops both)."""


def _print_version(value: bool) -> None:
    if value:
        from levtune.version import __version__

        typer.echo(f"levtune {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    ctx: typer.Context,
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                 help="print the version and exit"),
) -> None:
    """Without a command: the help (exit 0)."""
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit()


def _console(stderr: bool = False):
    from levtune.commands.console import console

    return console(stderr)


@app.command()
def design(
    config: Path = CONFIG_ARG,
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units) instead of tables"),
    output: Optional[str] = typer.Option(None, "--output", "-o", metavar=PATH,
                                         help="write the resolved design as TOML"),
    plot: Optional[str] = typer.Option(
        None, "--plot", metavar=PATH, help="draw the as-run loop gain (Bode, gain/phase margins), |S| with Ms and the "
        "gap/current step responses to FILE.png or FILE.svg (imports matplotlib only then)"),
    step: Optional[str] = typer.Option(None, "--step", metavar="GAP", help="gap set-point step for --plot, e.g. "
                                       "'0.1 mm' (the default, as in Figs. 9/12; negative moves toward the stator)"),
) -> None:
    """Design the current loop, the air-gap PID and the zero-current loop; analyse the closed
    loop as it will run."""
    from levtune.commands import design as command

    command.run(config, json=json, output=output, plot=plot, step=step)


@app.command("fit-inductance")
def fit_inductance(
    data: Path = typer.Argument(..., help="CSV of (gap, inductance) points, header e.g. "
                                "'gap \\[mm], inductance \\[mH]'", show_default=False),
    output: Optional[str] = typer.Option(
        None, "--output", "-o", metavar=PATH, help="write the \\[actuator.inductance] section to FILE.toml (never "
        "overwrites a file this command did not write)", show_default=False),
    gap_unit: Optional[str] = typer.Option(None, "--gap-unit", help="unit of the gap column, e.g. mm "
                                           "(overrides the header)", show_default=False),
    inductance_unit: Optional[str] = typer.Option(None, "--inductance-unit", help="unit of the "
                                                  "inductance column, e.g. mH (overrides the header)",
                                                  show_default=False),
    gap_range: Optional[str] = typer.Option(None, "--gap-range", help="min,max gap over which L must "
                                            "be positive and falling (gap unit; default: the data's range)",
                                            show_default=False),
    refine_steps: int = typer.Option(5, "--refine-steps", min=0, help="Gauss-Newton steps after the "
                                     "linear least-squares solution"),
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units) instead of tables"),
) -> None:
    """Fit L(x) = (p1 x + p2)/(x + q1) (thesis Eq. 2.23) to measured points: coefficients,
    residuals, the inverse x = f(L) for sensorless gap estimation, and the config section."""
    from levtune.commands import fit_inductance as command

    command.run(data, output=output, gap_unit=gap_unit, inductance_unit=inductance_unit, gap_range=gap_range,
                refine_steps=refine_steps, json=json)


@app.command("sweep-kc")
def sweep_kc(
    config: Path = CONFIG_ARG,
    kc_from: Optional[float] = typer.Option(None, "--from", help="first K_c of the range (default 2.5)",
                                            show_default=False),
    kc_to: Optional[float] = typer.Option(None, "--to", help="last K_c of the range (default 4.5)",
                                          show_default=False),
    step: Optional[float] = typer.Option(None, "--step", help="K_c step (default 0.5, as in Fig. 11)",
                                         show_default=False),
    points: Optional[int] = typer.Option(None, "--points", help="number of K_c values from --from to "
                                         "--to (instead of --step)", show_default=False),
    kc: Optional[str] = typer.Option(None, "--kc", help="explicit K_c values, e.g. 2.5,3,3.5 (instead "
                                     "of a range)", show_default=False),
    retune: bool = typer.Option(False, "--retune", help="recompute T_V (Eqs. 28, 32) and T_N = "
                                "tn_over_tv T_V at every K_c instead of holding the design's"),
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units, NaN as null)"),
    csv: Optional[str] = typer.Option(None, "--csv", metavar=PATH, help="write the rows to FILE (complex values as "
                                       "re/im columns)", show_default=False),
    plot: Optional[str] = typer.Option(None, "--plot", metavar=PATH, help="draw the pole-zero map (like Fig. 11) "
                                        "to FILE.png or FILE.svg", show_default=False),
    summary: bool = typer.Option(False, "--summary", help="compute every Eq. 40 row and all "
                                 "boundaries, print only the boundaries (for timing large sweeps)"),
) -> None:
    """Sweep the spring-constant factor K_c (c = K_c k_x, paper 000 Sec. 4.2, Figs. 10-11).

    For each K_c: the design (c, d, K_PID, T_V, T_N), its target oscillator (zeta, f0, f_d of
    Eqs. 33-35 -- not closed-loop poles), the poles and zeros of corrected Eq. 40 (ideal current
    loop and PID), the damping and frequencies of its complex pair, the dominant pole, and the
    poles and verdict of the as-run model (c). Below the table: the K_c stability limit of
    Eq. 40, the as-run stability interval and the K_c at which the pair turns real, each
    located to 1e-6 by root finding.

    By default T_V and T_N are held at the configured design (Fig. 11: the zeros stay fixed) and
    the as-run poles are the design's sampled loop with K_PID scaled, batched for any number of
    rows. With --retune the sampled loop is rebuilt for every K_c (about 1 ms each), so as-run
    columns are computed for at most 10^4 rows and left out (null, with a note) beyond; the
    boundaries then follow the retuned timing. --summary skips the as-run poles per row.
    Rows are computed and written in blocks, so memory stays bounded; more than 10^8 points are
    refused (a row is about 200 B in memory and 1 kB as JSON/CSV text: tens of GB). The
    terminal table shows at most 200 evenly spaced rows (--json/--csv hold all).
    """
    from levtune.commands import sweep_kc as command

    command.run(config, kc_from=kc_from, kc_to=kc_to, step=step, points=points, kc=kc, retune=retune,
                json=json, csv=csv, plot=plot, summary=summary)


@app.command()
def envelope(
    config: Path = CONFIG_ARG,
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units, NaN as null)"),
    csv: Optional[str] = typer.Option(None, "--csv", metavar=PATH, help="write one row per grid point and "
                                      "Monte Carlo sample to FILE", show_default=False),
    plot: Optional[str] = typer.Option(None, "--plot", metavar=PATH, help="draw the phase-margin and Ms maps "
                                       "over payload x gap and the yield histogram to FILE.png or FILE.svg",
                                       show_default=False),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", metavar="ADDRESS", envvar="LEVTUNE_SCHEDULER", show_envvar=False, show_default=False,
        help="dask.distributed scheduler, e.g. tcp://10.0.0.5:8786; default: in-process; env LEVTUNE_SCHEDULER"),
) -> None:
    """Judge the loop as run over the config's envelope section: payload, gap set-point,
    temperature and part tolerances.

    The controller designed at the nominal point is held fixed; at every grid point and Monte
    Carlo sample the operating point is found again from the physics and the loop as run
    (model (c), as in design) is analysed, all points in one batch. Prints the worst phase
    margin, gain margins, delay margin, Ms and zone and least damping, where each occurs and the
    nominal value beside it, and the share of points that hold the load, are stable and meet
    the requirements section (for the samples: the yield). A gap set-point axis is analysed with the
    zero-current loop switched off (it moves the gap to where the magnets carry the load).
    """
    from levtune.commands import envelope as command

    command.run(config, json=json, csv=csv, plot=plot, scheduler=scheduler)


@app.command()
def frf(
    config: Path = CONFIG_ARG,
    measured: Path = typer.Argument(..., help="measured frequency response (CSV; header e.g. "
                                    "'frequency_hz,magnitude_db,phase_deg,coherence')", show_default=False),
    what: str = typer.Option(..., "--what", metavar="sensitivity|loop|plant|current-loop", show_default=False,
                             help="what was measured: sensitivity (gap sensor + d)/d (ISO 14839-3), loop gain at the "
                             "gap sensor, plant gap/command, or current loop current/reference (docs/frf.md)"),
    plot: Optional[str] = typer.Option(None, "--plot", metavar=PATH, help="draw the Bode overlay of measurement and "
                                       "model to FILE.png or FILE.svg", show_default=False),
    json: bool = typer.Option(False, "--json", help="print one JSON object instead of tables"),
    tolerance_db: float = typer.Option(3.0, "--tolerance-db", help="magnitude difference that flags a band [dB]"),
    tolerance_deg: float = typer.Option(20.0, "--tolerance-deg", help="phase difference that flags a band [deg]"),
    min_coherence: float = typer.Option(0.6, "--min-coherence", help="coherence below which a point is weighted "
                                        "down: shown, but it flags no band and sets no measured Ms"),
) -> None:
    """Compare a measured frequency response with the loop as run (model (c)) at the measured
    frequencies: Ms and its ISO 14839-3 zone, the margins of a measured loop gain, the bands where
    model and measurement differ beyond the tolerances, the low-coherence points."""
    from levtune.commands import frf as command

    command.run(config, measured, what=what, plot=plot, json=json, tolerance_db=tolerance_db,
                tolerance_deg=tolerance_deg, min_coherence=min_coherence)


@app.command()
def identify(
    config: Path = CONFIG_ARG,
    measured: Path = typer.Argument(..., help="measured frequency response (CSV, as levtune frf reads it)",
                                    show_default=False),
    what: Optional[str] = typer.Option(None, "--what", metavar="sensitivity|loop|plant|current-loop",
                                       show_default=False, help="what was measured (docs/frf.md); or --log"),
    log: bool = typer.Option(False, "--log", help="MEASURED is a logged time response (time, gap_ref or "
                             "injection, gap, current), fitted by simulating the loop as run"),
    free: Optional[str] = typer.Option(None, "--free", metavar="k_i,k_x,...", show_default=False,
                                       help="the parameters to fit: mass, k_i, k_x, inductance, resistance, "
                                       "gap_sensor, current_sensor, delay (default k_i,k_x,delay; current-loop: "
                                       "inductance,resistance)"),
    output: Optional[str] = typer.Option(None, "--output", "-o", metavar=PATH, show_default=False,
                                         help="write the config with the identified values it has keys for"),
    json: bool = typer.Option(False, "--json", help="print one JSON object instead of tables"),
    min_coherence: float = typer.Option(0.6, "--min-coherence", help="coherence below which a point is weighted "
                                        "down (weight coherence / this)"),
) -> None:
    """Fit plant parameters (k_i, k_x, mass, coil L and R, sensor gains, extra gap delay) of the
    loop as run to a measured sensitivity, loop gain, plant or current loop by weighted nonlinear
    least squares, with 95 % intervals and the combinations the data cannot separate."""
    from levtune.commands import identify as command

    command.run(config, measured, what=what, free=free, output=output, json=json, min_coherence=min_coherence,
                log=log)


@app.command()
def schedule(
    config: Path = CONFIG_ARG,
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units, NaN as null)"),
    no_simulate: bool = typer.Option(False, "--no-simulate", help="the frozen-point analysis only, without the "
                                     "ramps and staircases on the nonlinear plant"),
) -> None:
    """Design the controllers at the breakpoints of the config's schedule section over the air gap
    and judge the interpolated controller as run.

    Each breakpoint gets the config's closed-form design at its own operating point (the gap and
    the holding current there). Prints the gain table with each breakpoint's margins as run, the worst
    case over the breakpoints and midpoints (the interpolated coefficients, frozen) beside the
    config's fixed design and the best single fixed design, then the scheduled controller on the
    nonlinear plant: ramps across the range at max_rate and staircases of stair_step, against the
    fixed controllers (time clamped, on the end stops, overshoot), and whether the rate is slow
    enough for the schedule.
    """
    from levtune.commands import schedule as command

    command.run(config, json=json, simulate=not no_simulate)


@app.command()
def tune(
    config: Path = CONFIG_ARG,
    output: Optional[str] = typer.Option(None, "--output", "-o", metavar=PATH, show_default=False, help=(
        "write the config with the tuned values to FILE.toml, its comments and layout kept, each changed "
        "value with the value it replaced")),
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units, NaN as null)"),
    seed: int = typer.Option(0, "--seed", help="seed of the search: the same seed gives the same result"),
    plot: Optional[str] = typer.Option(None, "--plot", metavar=PATH, show_default=False, help=(
        "draw the objective per generation and |S| before/after to FILE.png or FILE.svg")),
) -> None:
    """Search the controller parameters so that every requirement holds on the loop as run, over
    the envelope when the config has one, then optimise one objective inside that set.

    The free parameters are the config's own keys: those of the tune section's bounds, else those of
    the config's controller kinds within default bounds around the closed-form design. The closed-form
    design is the start and is shown as "before". Requirements are hard goals; with an envelope the
    search runs on the nominal point and the grid's corners, adds the worst grid point and searches again
    until the whole grid holds, then checks the yield on fresh Monte Carlo samples. Exit 0 when every
    requirement holds, 1 when none of the designs within the bounds meets them (the best compromise and
    the binding requirement are shown), 2 for bad input.
    """
    from levtune.commands import tune as command

    raise typer.Exit(command.run(config, output=output, json=json, seed=seed, plot=plot))


@app.command()
def schema(
    markdown: bool = typer.Option(False, "--markdown", help="print the config reference as Markdown tables"),
) -> None:
    """Print the JSON Schema of the config (for editors such as Even Better TOML)."""
    if markdown:
        from levtune.config import reference_markdown

        typer.echo(reference_markdown(), nl=False)
        return
    import json as json_module

    from levtune.config import json_schema

    typer.echo(json_module.dumps(json_schema(), indent=2))


@app.command()
def init(path: str = typer.Argument("actuator.toml",
                                    help="where to write the starter config")) -> None:
    """Write a commented starter config (the paper's actuator); refuses to overwrite."""
    from levtune.errors import ConfigError
    from levtune.files import check_output_path, starter_config, write_new

    if os.path.lexists(path) and not os.path.isdir(path):
        raise ConfigError("file exists; levtune init never overwrites (choose another path)", file=path)
    target = check_output_path(path, "PATH", example="actuator.toml")
    write_new(target, starter_config())
    typer.echo(f"wrote {target}", err=True)


class CheckFormat(str, Enum):
    text = "text"
    json = "json"
    github = "github"
    junit = "junit"


@app.command()
def check(
    paths: list[Path] = typer.Argument(
        ..., help="configs (TOML) and directories, searched recursively for *.toml", show_default=False
    ),
    format: CheckFormat = typer.Option(
        CheckFormat.text, "--format", "-f",
        help="text (one finding per line), json (one object per config), github (workflow "
        "annotations at the TOML line), junit (JUnit XML)",
    ),
    output: Optional[str] = typer.Option(
        None, "--output", "-o", metavar=PATH, help="write the report to FILE; the text report then goes to stdout"
    ),
    headers: Optional[str] = typer.Option(
        None, "--headers", metavar=PATH, help="directory of committed headers: each must equal what export-header "
        "writes (unified diff when not)",
    ),
) -> None:
    r"""Check configs against their \[requirements] (defaults: phase margin >= 30 deg, gain
    margins >= 6 dB, ISO 14839-3 zone A, discrete stability) on the loop as run. Exit 0 all
    pass, 1 a requirement or header failed, 2 a config is invalid."""
    from levtune.commands import check as checker
    from levtune.commands import check_output
    from levtune.files import check_output_path

    extension = {"text": "txt", "github": "txt", "json": "json", "junit": "xml"}[format.value]
    output_path = None if output is None else check_output_path(output, "--output", example=f"check.{extension}",
                                                                 inputs=paths)
    skipped: list[tuple[str, str]] = []
    reports = checker.check_paths(paths, headers=None if headers is None else checker.headers_dir(headers),
                                  skipped=skipped)
    if skipped:
        from levtune.commands.console import note

        note(checker.skipped_line(skipped))
    text = check_output.render(reports, format.value)
    if output_path is not None:
        from levtune.files import write_atomic

        write_atomic(output_path, text)
        text = check_output.render(reports, "text")
    typer.echo(text, nl=False)
    raise typer.Exit(checker.exit_code(reports))


@app.command("export-header")
def export_header(
    config: Path = CONFIG_ARG,
    target: Optional[str] = typer.Option(
        None, "--target", help="stm32 (+ CMSIS-DSP arm_pid, PWM timer), c2000 (+ TI DCL initialisers) "
        "or generic; default: \\[export] target, else generic", show_default=False),
    output: Optional[str] = typer.Option(
        None, "--output", "-o", metavar=PATH, help="header file ('-' = stdout); default: \\[export] file, else "
        "<config stem>.h next to the config", show_default=False),
    prefix: Optional[str] = typer.Option(
        None, "--prefix", help="prefix of every C identifier; default: \\[export] prefix, else levtune_",
        show_default=False),
    fixed: Optional[str] = typer.Option(
        None, "--fixed", help="q15 or q31: integer controllers for FPU-less parts", show_default=False),
    timer_clock: Optional[str] = typer.Option(
        None, "--timer-clock", help="stm32 timer clock [Hz], e.g. 216e6 or '216 MHz' (default 216 MHz)",
        show_default=False),
    force: bool = typer.Option(False, "--force", help="export even when the loop as run is unstable or "
                               "fails a requirement of levtune check (the header records it)"),
) -> None:
    """Write the C99 header the firmware ships: the discrete controllers exactly as analysed."""
    from levtune.commands import export_header as command

    command.run(config, target=target, output=output, prefix=prefix, fixed=fixed, timer_clock=timer_clock,
                force=force)


@app.command()
def trace(
    config: Path = CONFIG_ARG,
    loop: str = typer.Option(..., "--loop", help="current, gap, zero-current, state-feedback, observer, "
                             "dob, sensorless or excitation", show_default=False),
    input: Optional[Path] = typer.Option(None, "--input", "-i", help="CSV with a header row naming the step "
                               "function's arguments, absolute SI values (current: i_ref, i_meas; gap: "
                               "gap_ref, gap_meas, or gap_ref, gap_est, vel_est behind an observer; "
                               "zero-current: i_meas; observer: i_meas, gap_meas; dob: i_ref, i_applied, "
                               "gap_meas; state-feedback: gap_ref, gap_meas, i_meas, zero power without "
                               "gap_ref; sensorless: duty, i_meas, one row per ADC sample, the duty read at "
                               "each PWM period's first sample; excitation: none, it writes n, excitation "
                               "for the whole measurement of \\[excitation])", show_default=False),
    output: Optional[str] = typer.Option(None, "--output", "-o", metavar=PATH, help="write the CSV to "
                                         "FILE instead of stdout ('-' = stdout)", show_default=False),
    fixed: Optional[str] = typer.Option(
        None, "--fixed", help="q15 or q31: the fixed-point header's integer arithmetic, on the integers its "
        "step functions take and return (value = q 2^E, E in the header); default: \\[export] fixed, else "
        "float32 (sensorless and excitation: float32 only)", show_default=False),
) -> None:
    """Run levtune's reference difference equations (float32 or the fixed-point integers, exactly
    as the header computes) on an input sequence; prints the inputs and the step function's
    outputs as CSV."""
    from levtune.commands import trace as command

    command.run(config, loop=loop, input=input, output=output, fixed=fixed)


class PwmMode(str, Enum):
    averaged = "averaged"
    switched = "switched"


class SimEngine(str, Enum):
    auto = "auto"
    kernel = "kernel"
    numpy = "numpy"


@app.command()
def simulate(
    config: Path = CONFIG_ARG,
    step: Optional[str] = typer.Option(None, "--step", metavar="GAP", help="set-point step, e.g. '0.1 mm' "
                                       "(+ opens the gap; zero power: released that far from equilibrium)"),
    ramp: Optional[tuple[str, str, str]] = typer.Option(
        None, "--ramp", metavar="FROM TO RATE", help="set-point ramp, e.g. '0.8 mm' '1.3 mm' '1 mm/s' (paper Fig. 13)"),
    payload: Optional[tuple[str, str]] = typer.Option(
        None, "--payload", metavar="MASS AT", help="payload put on at time AT, e.g. '0.88 kg' '0.5 s' (thesis Fig. 5.6)"),
    force: Optional[tuple[str, str]] = typer.Option(
        None, "--force", metavar="N AT", help="external force from time AT, + away from the stator"),
    lift_off: bool = typer.Option(False, "--lift-off", help="start at rest on the far end stop, ramp the set point "
                                  "to the operating gap"),
    duration: Optional[str] = typer.Option(None, "--duration", metavar="T", help="simulated time of the scenarios "
                                           "given as options (default: the design's settling time after the event)"),
    resistance_step: Optional[tuple[str, str]] = typer.Option(
        None, "--resistance-step", metavar="DR AT", help="the coil resistance changes by DR at time AT in every "
        "scenario, e.g. '0.3 ohm' '1 s' (thesis Fig. 4.10; with \\[sensorless] needs --pwm switched)"),
    pwm: PwmMode = typer.Option(PwmMode.averaged, "--pwm", help="H-bridge: averaged over the PWM period, or switched "
                                "centre-aligned PWM (shows the current ripple; with \\[sensorless] edge-aligned, the "
                                "firmware estimator reading the ripple)"),
    no_noise: bool = typer.Option(False, "--no-noise", help="leave out the \\[sensors.*] noise"),
    seed: int = typer.Option(0, "--seed", help="seed of the sensor noise and of the Monte Carlo draw"),
    monte_carlo: Optional[int] = typer.Option(None, "--monte-carlo", metavar="N", help="also run N Monte Carlo "
                                              "variants from \\[envelope] of the first scenario, as one batch"),
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units) instead of tables"),
    csv: Optional[str] = typer.Option(None, "--csv", metavar=PATH, help="write every sample of every scenario as CSV"),
    decimate: int = typer.Option(1, "--decimate", metavar="N", help="with --csv: write every N-th sample only "
                                 "(from t = 0)"),
    plot: Optional[str] = typer.Option(None, "--plot", metavar=PATH, help="draw gap, current and command, voltage "
                                       "against time to FILE.png or FILE.svg"),
    engine: SimEngine = typer.Option(SimEngine.auto, "--engine", help="auto: the compiled kernel where a C compiler "
                                     "is found, else numpy (the same numbers)"),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", metavar="ADDRESS", envvar="LEVTUNE_SCHEDULER", show_envvar=False, show_default=False,
        help="dask.distributed scheduler, e.g. tcp://10.0.0.5:8786; default: in-process; env LEVTUNE_SCHEDULER"),
    excite: bool = typer.Option(False, "--excite", help="run the \\[excitation] measurement instead of the "
                                "scenarios and estimate the frequency response it measures (docs/excitation.md)"),
    output: Optional[str] = typer.Option(None, "--output", "-o", metavar=PATH, help="with --excite: write the "
                                         "measured FRF as CSV (frequency_hz, magnitude_db, phase_deg, coherence)",
                                         show_default=False),
    fixed: bool = typer.Option(False, "--fixed", help="with \\[schedule]: run the config's own fixed design instead "
                               "of the scheduled controller"),
    plant: Optional[Path] = typer.Option(None, "--plant", metavar="PLANT.toml", show_default=False,
                                         help="with --excite: run CONFIG's controllers on the \\[actuator] of PLANT.toml "
                                         "(a rig whose physics differ from the config's)"),
) -> None:
    """Simulate the loop as it runs (the exported float32 controllers, sensors, H-bridge) on the
    nonlinear plant: set-point steps and ramps, payload, force, lift-off; metrics, traces, plots;
    Monte Carlo batches over \\[envelope]; the \\[excitation] measurement (--excite)."""
    if excite or output is not None or plant is not None:
        from levtune.commands import excite as measure

        given = {"--step": step is not None, "--ramp": ramp is not None, "--payload": payload is not None,
                 "--force": force is not None, "--lift-off": lift_off, "--duration": duration is not None,
                 "--resistance-step": resistance_step is not None, "--monte-carlo": monte_carlo is not None,
                 "--csv": csv is not None, "--decimate": decimate != 1, "--plot": plot is not None,
                 "--scheduler": scheduler is not None, "--fixed": fixed}
        measure.check_options(excite, output, given, plant)
        measure.run(config, output=output, pwm=pwm.value, noise=not no_noise, seed=seed, json=json,
                    engine=engine.value, plant=plant)
        return
    from levtune.commands import simulate as command

    command.run(config, step=step, ramp=ramp, payload=payload, force=force, lift_off=lift_off, duration=duration,
                resistance_step=resistance_step, pwm=pwm.value, noise=not no_noise, seed=seed, monte_carlo=monte_carlo, json=json, csv=csv,
                decimate=decimate, plot=plot, engine=engine.value, scheduler=scheduler, fixed=fixed)


def _reflowed(doc: str | None) -> str | None:
    """A docstring with each paragraph on one line: typer's rich help keeps the single line
    breaks of every paragraph after the first, which wraps them mid-sentence on any terminal."""
    if not doc:
        return doc
    import inspect

    return "\n\n".join(p if p.startswith("\b") else " ".join(p.split("\n"))
                       for p in inspect.cleandoc(doc).split("\n\n"))


for _info in app.registered_commands:
    if _info.cls in (None, typer.core.TyperCommand):
        _info.cls = _Command
    if _info.callback is not None:
        _info.callback.__doc__ = _reflowed(_info.callback.__doc__)


def report_error(exc) -> int:
    """Print a user error (ConfigError) on stderr as one message; the exit code, 2."""
    from rich.markup import escape

    _console(stderr=True).print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)
    return 2


def _name(info) -> str:
    """The name a registered command is invoked by (as typer names it)."""
    return info.name or typer.main.get_command_name(info.callback.__name__)


@functools.cache
def _command(name: str | None = None):
    """The click command of ``app``, built once (typer builds it from the commands' signatures).

    With ``name``, a registered command's name: the group with that command only, which is all
    that running it reads (its own parsing, help and errors); building the options of every
    other command would cost each run as much as parsing the config."""
    if name is None:
        return typer.main.get_command(app)
    one = copy.copy(app)
    one.registered_commands = [info for info in app.registered_commands if _name(info) == name]
    return typer.main.get_group(one)


def run(argv: list[str]) -> int:
    """Run the CLI on ``argv`` (without the program name) and return the exit code: 0, 1 for
    findings (``check``), 2 for a user error, printed as one message, never a traceback."""
    from levtune import collector
    from levtune.errors import ConfigError

    try:
        name = argv[0] if argv and argv[0] in {_name(info) for info in app.registered_commands} else None
        with collector.paused(name):
            _command(name).main(args=argv, prog_name="levtune")
    except SystemExit as done:
        code = done.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except ConfigError as exc:
        return report_error(exc)
    except Exception as exc:  # a bug, not the user's: one line, the file, where to report it
        if os.environ.get("LEVTUNE_TRACEBACK"):
            raise
        return report_internal_error(exc, argv)
    return 0


def report_internal_error(exc: Exception, argv: list[str]) -> int:
    """The last-resort message for an unexpected exception: "internal error", the file the
    command was working on, the exception, and where to report it; the exit code, 2."""
    from rich.markup import escape

    from levtune.version import __version__

    files = [a for a in argv if not a.startswith("-") and os.path.isfile(a)]
    where = f"{files[0]}: " if files else ""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())[:200]
    _console(stderr=True).print(
        f"[red]internal error:[/red] {escape(where)}{escape(text)} (levtune {__version__}); this is a "
        "bug in levtune, not in your input: please report it to the levtune issue tracker with the "
        "config and the command line (LEVTUNE_TRACEBACK=1 shows the traceback)", soft_wrap=True)
    return 2


def main() -> None:
    """Console entry point (see ``run``)."""
    # levtune's matrices have a few dozen rows at most: BLAS threads only add synchronisation,
    # and on a loaded machine they cost far more than they give (levtune check of 100 configs:
    # 40 s instead of 7 s with two cores busy). Set before numpy loads; the user's value wins.
    for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(variable, "1")
    # The compiled kernels' OpenMP threads (levtune.compiled.threads, their own num_threads) sleep
    # between parallel regions instead of spinning: a spinning thread takes the core the Python
    # code between the regions runs on when other work holds the rest (sweep-kc rows: 10-20%
    # slower with two busy cores). Set before a kernel loads libgomp; the user's value wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # pydantic looks for plugins (the "pydantic" entry points of every installed distribution)
    # when it builds the first config model: a scan of site-packages on every run, for
    # instrumentation levtune does not use. typer already builds its parameter validators with
    # plugins off; the user's value wins here too.
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    # With every plugin off, pydantic's loader has nothing to find: spare its import of
    # importlib.metadata (levtune.plugins_off; the real loader for anything else).
    from levtune import plugins_off

    plugins_off.install()
    code = run(sys.argv[1:])
    from levtune import collector  # the collector's last pass would only walk what the exit frees

    collector.before_exit()
    sys.exit(code)
