"""The actuator as the simulator integrates it: force, inductance and motional coefficient as
quadratics in the coil current whose coefficients are tabulated along the gap and interpolated by
Catmull-Rom (Keys' cubic convolution).

Why: one engine (numpy along the batch axis, or the compiled kernel of ``simulation.kernel``)
runs every actuator model and every Monte Carlo variant without knowing its formulas; each
formula stays in one place (``levtune.plant``). Every model of ``plant.nonlinear`` is exactly
quadratic in the current at a fixed gap (the flux is affine in it: paper 000 Eqs. 6-8, thesis
Eqs. 2.6, 2.23, 5.3), so the current needs no grid; :func:`tabulate` checks it (ConfigError
otherwise). Along the gap the cubic convolution has O(h^3) error: on the default 513 nodes the
force and k_x are within ~1e-7 relative of the model's.

Equations of motion (ERRATA, common sign convention; F the attractive magnetic force, the gap
x grows away from the stator, F_ext [N] pushes away from the stator like the weight):

    dx/dt = x'
    m x'' = m g - F(x, i) + F_ext                     (Newton, end stops at gap_range, inelastic)
    L(x, i) di/dt = v - R i + c(x, i) x'              (thesis Eq. 2.19; c = -M = -d psi/dx, the
                                                       motional coefficient, k_i at the point)

Linearised at the operating point (x0, I_0) these are ``loop.blocks.coil_plant``:
m dx'' = -k_x dx - k_i di, L0 di' = dv - R di + k_i dx'.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass, replace

import numpy as np

from levtune.errors import ConfigError
from levtune.plant.nonlinear import end_stop

GRID = 513
"""Gap nodes of a single run."""
BATCH_GRID = 257
"""Gap nodes of a Monte Carlo variant."""
QUADRATIC_TOLERANCE = 1e-9
"""Largest deviation from a quadratic in the current, relative to the largest value [-]."""


@dataclass(frozen=True)
class PlantTable:
    """Tabulated plants, one per run along the first axis (1 = shared by every run).

    gap0 [m], dgap [m]: first node and spacing of the gap axis; coefficients: shape (runs,
    n_gap, 9), at each node (F0, F1, F2, L0, L1, L2, c0, c1, c2) with F = F0 + F1 i + F2 i^2 [N]
    and likewise L [H], c [V s/m]; mass [kg], resistance [Ohm]: shape (runs,); gravity
    [m/s^2]; gap_range (low, high) [m], the end stops; linear_only: the linearised plant (model
    "linearized"); model: the force model; notes: what the output says about the model;
    sensor_gains: (runs, 2) factors 1 + e on the gap and current sensors (Monte Carlo
    tolerances, envelope gap_sensor_gain / current_sensor_gain; None: 1).
    """

    gap0: float
    dgap: float
    coefficients: np.ndarray
    mass: np.ndarray
    resistance: np.ndarray
    gravity: float
    gap_range: tuple[float, float]
    linear_only: bool = False
    model: str = ""
    notes: tuple[str, ...] = ()
    sensor_gains: np.ndarray | None = None
    plants: tuple = ()
    """the plant.nonlinear.NonlinearPlant of each run (from_plant; () for a table of functions)"""

    @property
    def gains(self) -> np.ndarray:
        """(runs, 2): the factors on the gap and current sensors' readings (1: nominal)."""
        return np.ones((self.runs, 2)) if self.sensor_gains is None else self.sensor_gains

    @property
    def runs(self) -> int:
        return self.coefficients.shape[0]

    @property
    def nodes(self) -> int:
        return self.coefficients.shape[1]

    def run(self, r: int) -> "PlantTable":
        """The plant of run ``r`` alone."""
        if self.runs == 1:
            return self
        return replace(self, coefficients=self.coefficients[r:r + 1], mass=self.mass[r:r + 1],
                       resistance=self.resistance[r:r + 1], sensor_gains=self.gains[r:r + 1],
                       plants=self.plants[r:r + 1])


def current_scale(config) -> float:
    """The current [A] the quadratics are fitted over: 1.2 max(|current limits|, V_dc / R)."""
    low, high = config.drive.current_limits
    return 1.2 * max(abs(low), abs(high), config.drive.dc_link / config.actuator.coil.resistance)


def tabulate(functions, config, *, shape=GRID, mass=None, resistance=None, gravity=None,
             linear_only=False, model="", notes=(), check=True) -> PlantTable:
    """Tables of ``functions`` = (force, inductance, motional c), each f(gap, current) vectorised
    [N], [H], [V s/m], on ``shape`` gap nodes spanning gap_range; mass, resistance and gravity
    default to the config's. The functions may return a leading run axis, (runs, shape, 3) for
    the (shape, 1) gaps and (1, 3) currents they are given (parameters of shape (runs, 1, 1)),
    with mass and resistance then one per run. ConfigError if a function is not quadratic in
    the current (checked unless ``check`` is False: a Monte Carlo variant of a model whose
    nominal table passed)."""
    low, high = config.actuator.gap_range
    gaps = np.linspace(low, high, shape)[:, None]
    s = current_scale(config)
    fit = np.array([-s, 0.0, s])[None, :]
    probe = np.array([-2.0 * s, -0.37 * s, 0.61 * s, 2.0 * s])[None, :]
    columns = []
    for f, name in zip(functions, ("force", "inductance", "motional coefficient")):
        values = np.asarray(f(gaps, fit), dtype=float)
        values = np.broadcast_to(values, np.broadcast_shapes(values.shape, (shape, 3))).reshape(-1, shape, 3)
        c0 = values[..., 1]
        c1 = (values[..., 2] - values[..., 0]) / (2.0 * s)
        c2 = (values[..., 2] + values[..., 0] - 2.0 * values[..., 1]) / (2.0 * s * s)
        if check and not _quadratic(f, gaps, probe, c0, c1, c2):
            raise ConfigError(f"the {model or 'actuator'} model's {name} is not quadratic in the coil current; "
                              "levtune simulate tabulates it as one (every model of plant.nonlinear is)",
                              key="actuator.model")
        columns += [c0, c1, c2]
    runs = max(*(c.shape[0] for c in columns), np.size(mass), np.size(resistance))
    coefficients = np.stack([np.broadcast_to(c, (runs, shape)) for c in columns], axis=-1)
    return PlantTable(
        gap0=float(low), dgap=float(gaps[1, 0] - gaps[0, 0]), coefficients=coefficients,
        mass=_per_run(config.actuator.mass if mass is None else mass, runs),
        resistance=_per_run(config.actuator.coil.resistance if resistance is None else resistance, runs),
        gravity=float(config.environment.gravity if gravity is None else gravity),
        gap_range=(float(low), float(high)), linear_only=linear_only, model=model, notes=tuple(notes))


def _per_run(value, runs: int) -> np.ndarray:
    """``value`` (one, or one per run) as a float array of shape (runs,)."""
    return np.broadcast_to(np.asarray(value, dtype=float).ravel(), (runs,)).copy()


def _quadratic(f, gaps, probe, c0, c1, c2) -> bool:
    """Whether f(gaps, probe) is the quadratic c0 + c1 i + c2 i^2 (c: (runs, nodes)) to
    QUADRATIC_TOLERANCE of the largest value."""
    checks = np.asarray(f(gaps, probe), dtype=float)
    checks = np.broadcast_to(checks, np.broadcast_shapes(checks.shape, (gaps.shape[0], probe.size)))
    model_values = c0[..., None] + probe * (c1[..., None] + probe * c2[..., None])
    scale = max(float(np.max(np.abs(checks))), 1e-300)
    return bool(np.max(np.abs(model_values - checks)) <= QUADRATIC_TOLERANCE * scale)


def from_plant(plant, config, shape=GRID, check=True) -> PlantTable:
    """The table of a ``plant.nonlinear.NonlinearPlant`` (its force, inductance and motional
    coefficient c = -M = -dpsi/dx) on the gap nodes of ``config``."""
    return from_plants([plant], config, shape, check)


def from_plants(plants, config, shape=GRID, check=True) -> PlantTable:
    """The tables of several NonlinearPlants of one actuator model (Monte Carlo variants), one
    run each, in one vectorised pass: their magnetic links merged into one whose parameters
    that differ are arrays along the run axis (:func:`along_runs`; ``plant.nonlinear``'s
    functions broadcast over them), so every coefficient is the one :func:`from_plant` gives
    the plant alone, bit for bit. Gravity, model and notes are the first plant's."""
    first = plants[0]
    magnetics = along_runs([p.magnetics for p in plants])

    def motional(g, i):
        return -magnetics.motional(g, i)

    table = tabulate((magnetics.force, magnetics.inductance, motional), config, shape=shape,
                     mass=[p.mass for p in plants], resistance=[p.resistance for p in plants], gravity=first.gravity,
                     linear_only=first.linear_only, model=first.model, notes=first.notes, check=check)
    return replace(table, plants=tuple(plants))


def along_runs(values):
    """One object standing for ``values`` (one per run, all of one type): a dataclass field by
    field; a number that differs between them an array of shape (runs, 1, 1), which broadcasts
    against tabulate's (gap, current) grid; anything else equal between them the first's
    (ValueError where it differs: no array of it would broadcast)."""
    first = values[0]
    if is_dataclass(first) and not isinstance(first, type):
        return replace(first, **{f.name: along_runs([getattr(v, f.name) for v in values])
                                 for f in fields(first) if f.init})
    numeric = isinstance(first, (int, float, np.number)) and not isinstance(first, bool)
    if numeric and any(v != first for v in values[1:]):
        return np.array(values, dtype=float).reshape(-1, 1, 1)
    if not numeric and any(not _same(v, first) for v in values[1:]):
        raise ValueError(f"the runs' {type(first).__name__} values differ; only numbers can vary along the runs")
    return first


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return bool(a == b)


def design_table(design, config=None, shape=GRID) -> PlantTable:
    """The table of the nonlinear plant of ``config`` (default: the design's own, linearised at
    the design's operating point)."""
    from levtune.plant.nonlinear import nonlinear_plant

    if config is None:
        return from_plant(nonlinear_plant(design.config, design.operating_point), design.config, shape)
    return from_plant(nonlinear_plant(config), config, shape)


def stack(tables: list[PlantTable]) -> PlantTable:
    """One PlantTable of several (same gap nodes) along the run axis."""
    first = tables[0]
    return replace(first, coefficients=np.concatenate([t.coefficients for t in tables]),
                   mass=np.concatenate([t.mass for t in tables]),
                   resistance=np.concatenate([t.resistance for t in tables]),
                   sensor_gains=np.concatenate([t.gains for t in tables]),
                   plants=sum((t.plants for t in tables), ()))


def _weights(t):
    """Catmull-Rom weights of the nodes j-1, j, j+1, j+2 at fraction t of the cell [j, j+1]."""
    t2, t3 = t * t, t * t * t
    return ((-t3 + 2.0 * t2 - t) * 0.5, (3.0 * t3 - 5.0 * t2 + 2.0) * 0.5,
            (-3.0 * t3 + 4.0 * t2 + t) * 0.5, (t3 - t2) * 0.5)


def interpolate(table: PlantTable, gap, current, runs=None):
    """(F, L, c) at ``gap``, ``current`` (arrays of one value per run; or of any length with
    ``runs`` the run of each value, or slice(None) for every run at every gap: shape (runs,
    gaps)): the coefficients by Catmull-Rom along the gap (clamped to the nodes), the
    quadratics in the current by Horner."""
    c = _along_gap(table, gap, runs, slice(None))
    return [c[..., k] + current * (c[..., k + 1] + current * c[..., k + 2]) for k in (0, 3, 6)]


def _along_gap(table: PlantTable, gap, runs, columns: slice):
    """The coefficients ``columns`` interpolated at ``gap`` (see :func:`interpolate`)."""
    n = table.nodes
    u = np.clip((gap - table.gap0) / table.dgap, 0.0, n - 1.0)
    j = np.clip(np.floor(u), 1.0, n - 3.0)
    t = u - j
    j = j.astype(np.intp)
    w = _weights(t)
    if runs is None:
        runs = np.arange(gap.shape[0]) if table.runs > 1 else np.zeros(gap.shape[0], dtype=np.intp)
    data = table.coefficients[..., columns]
    return w[0][:, None] * data[runs, j - 1] + w[1][:, None] * data[runs, j] + w[2][:, None] * data[runs, j + 1] \
        + w[3][:, None] * data[runs, j + 2]


def balance_gaps(table: PlantTable, payload: float, force: float, gap_range) -> np.ndarray:
    """Per run, the gap in gap_range (low, high) [m] where the magnets alone (coil at 0 A) carry
    the run's weight with ``payload`` [kg] and the external ``force`` [N]: the closed form of the
    run's plant (``plant.nonlinear.NonlinearPlant.balance_gap``); NaN where there is none in
    gap_range."""
    low, high = gap_range
    with np.errstate(all="ignore"):
        gaps = np.array([float(p.balance_gap(0.0, mass=float(m) + payload, external_force=force))
                         for p, m in zip(table.plants, table.mass)])
    return np.where(np.isfinite(gaps) & (gaps >= low) & (gaps <= high), gaps, np.nan)


def derivatives(table: PlantTable, gap, velocity, current, voltage, mass, external_force):
    """(dx/dt, dx'/dt, di/dt) of the module docstring's equations, one value per run, with the
    end-stop rule of ``plant.nonlinear.end_stop``: on a stop a velocity into it is lost, and a
    resting carrier pressed on it feels no net force; the model is read at the gap held at the stop."""
    held = np.clip(gap, *table.gap_range)
    force, inductance, motional = interpolate(table, held, current)
    stop = end_stop(gap, velocity, mass * table.gravity - force + external_force, table.gap_range)
    dcurrent = (voltage - table.resistance * current + motional * stop.velocity) / inductance
    return stop.velocity, stop.net_force / mass, dcurrent
