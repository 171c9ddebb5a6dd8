"""The actuator as the simulator integrates it: force, inductance and motional coefficient tabulated
on a (gap, current) grid and interpolated by bicubic Catmull-Rom (Keys' cubic convolution).

Why tables: one engine (numpy along the batch axis, or the compiled kernel of
``simulation.kernel``) runs every actuator model and every Monte Carlo variant of it without
knowing its formulas; each formula stays in one place (``levtune.plant``). The cubic
convolution reproduces quadratics exactly (the force of every model is quadratic in the current
at a fixed gap) and has O(h^3) error elsewhere: on the default 257 x 129 grid the force and its
gap derivative k_x are within ~1e-6 relative of the model's over the gap range.

Equations of motion (ERRATA, common sign convention; F the attractive magnetic force, the gap
x grows away from the stator, F_ext [N] pushes away from the stator like the weight):

    dx/dt = x'
    m x'' = m g - F(x, i) + F_ext                     (Newton, end stops at gap_range, inelastic)
    L(x, i) di/dt = v - R i + c(x, i) x'              (thesis Eq. 2.19; c = k_i(x, i), the motional
                                                       coefficient, -d psi/dx)

Linearised at the operating point (x0, I_0) these are ``loop.blocks.coil_plant``:
m dx'' = -k_x dx - k_i di, L0 di' = dv - R di + k_i dx'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRID = (257, 129)
"""Default (gap, current) nodes of a single run."""
BATCH_GRID = (129, 65)
"""Nodes of a Monte Carlo variant (many tables are held at once)."""


@dataclass(frozen=True)
class PlantTable:
    """Tabulated plants, one per run along the first axis (1 = shared by every run).

    gap0 [m], dgap [m]: first node and spacing of the gap axis; cur0 [A], dcur [A] likewise;
    force [N], inductance [H], motional [V s/m]: shape (runs, n_gap, n_cur); mass [kg],
    resistance [Ohm]: shape (runs,); gravity [m/s^2]; gap_range (low, high) [m], the end stops;
    linear_only: the tables are the linearised plant (model "linearized"); model: the force model.
    """

    gap0: float
    dgap: float
    cur0: float
    dcur: float
    force: np.ndarray
    inductance: np.ndarray
    motional: np.ndarray
    mass: np.ndarray
    resistance: np.ndarray
    gravity: float
    gap_range: tuple[float, float]
    linear_only: bool = False
    model: str = ""

    @property
    def runs(self) -> int:
        return self.force.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.force.shape[1], self.force.shape[2]


def current_span(config) -> float:
    """Half-width of the current axis [A]: every current the drive can reach, 1.2 max(|current
    limits|, V_dc / R) (the coil current is voltage-driven and may pass the command's clamp)."""
    low, high = config.drive.current_limits
    return 1.2 * max(abs(low), abs(high), config.drive.dc_link / config.actuator.coil.resistance)


def axes(config, shape=GRID):
    """(gaps, currents): the grid nodes [m], [A], the gap axis spanning gap_range."""
    low, high = config.actuator.gap_range
    span = current_span(config)
    return np.linspace(low, high, shape[0]), np.linspace(-span, span, shape[1])


def tabulate(functions, config, *, shape=GRID, mass=None, resistance=None, gravity=None,
             linear_only=False, model="") -> PlantTable:
    """Tables of ``functions`` = (force, inductance, motional), each f(gap, current) vectorised
    [N], [H], [V s/m], on :func:`axes` of ``config``; mass, resistance and gravity default to the
    config's."""
    gaps, currents = axes(config, shape)
    g, i = np.meshgrid(gaps, currents, indexing="ij")
    force, inductance, motional = (np.broadcast_to(np.asarray(f(g, i), dtype=float), g.shape)[None].copy()
                                   for f in functions)
    return PlantTable(
        gap0=float(gaps[0]), dgap=float(gaps[1] - gaps[0]), cur0=float(currents[0]),
        dcur=float(currents[1] - currents[0]), force=force, inductance=inductance, motional=motional,
        mass=np.array([config.actuator.mass if mass is None else mass], dtype=float),
        resistance=np.array([config.actuator.coil.resistance if resistance is None else resistance], dtype=float),
        gravity=float(config.environment.gravity if gravity is None else gravity),
        gap_range=tuple(config.actuator.gap_range), linear_only=linear_only, model=model)


def linear_functions(op, gravity: float):
    """The linearised plant as (force, inductance, motional) functions: F = m g + k_x (x - x0) +
    k_i (i - I_0), L = L0, c = k_i (exactly ``coil_plant`` at every point)."""
    weight = op.mass * gravity

    def force(g, i):
        return weight + op.k_x * (g - op.gap) + op.k_i * (i - op.bias_current)

    def inductance(g, i):
        return np.full(np.broadcast(g, i).shape, op.inductance)

    def motional(g, i):
        return np.full(np.broadcast(g, i).shape, op.k_i)

    return force, inductance, motional


def stack(tables: list[PlantTable]) -> PlantTable:
    """One PlantTable of several (same grid) along the run axis."""
    first = tables[0]
    return PlantTable(
        first.gap0, first.dgap, first.cur0, first.dcur,
        np.concatenate([t.force for t in tables]), np.concatenate([t.inductance for t in tables]),
        np.concatenate([t.motional for t in tables]), np.concatenate([t.mass for t in tables]),
        np.concatenate([t.resistance for t in tables]), first.gravity, first.gap_range,
        first.linear_only, first.model)


def _weights(t):
    """Catmull-Rom weights of the nodes j-1, j, j+1, j+2 at fraction t of the cell [j, j+1]."""
    t2, t3 = t * t, t * t * t
    return ((-t3 + 2.0 * t2 - t) * 0.5, (3.0 * t3 - 5.0 * t2 + 2.0) * 0.5,
            (-3.0 * t3 + 4.0 * t2 + t) * 0.5, (t3 - t2) * 0.5)


def _cell(value, origin, spacing, n):
    """(cell index j in 1..n-3, fraction t) of ``value`` on an axis (clamped to the axis)."""
    u = np.clip((value - origin) / spacing, 0.0, n - 1.0)
    j = np.clip(np.floor(u), 1.0, n - 3.0)
    return j.astype(np.intp), u - j


def interpolate(table: PlantTable, gap, current):
    """(F, L, c) at ``gap``, ``current`` (arrays of one value per run) by bicubic Catmull-Rom."""
    ng, ni = table.shape
    jg, tg = _cell(gap, table.gap0, table.dgap, ng)
    ji, ti = _cell(current, table.cur0, table.dcur, ni)
    wg, wi = _weights(tg), _weights(ti)
    runs = np.arange(gap.shape[0]) if table.runs > 1 else np.zeros(gap.shape[0], dtype=np.intp)
    out = []
    for data in (table.force, table.inductance, table.motional):
        total = np.zeros(gap.shape)
        for a in range(4):
            row = np.zeros(gap.shape)
            for b in range(4):
                row += wi[b] * data[runs, jg + (a - 1), ji + (b - 1)]
            total += wg[a] * row
        out.append(total)
    return out


def derivatives(table: PlantTable, gap, velocity, current, voltage, mass, external_force):
    """(dx/dt, dx'/dt, di/dt) of the module docstring's equations, one value per run."""
    force, inductance, motional = interpolate(table, gap, current)
    dvelocity = table.gravity + (external_force - force) / mass
    dcurrent = (voltage - table.resistance * current + motional * velocity) / inductance
    return velocity, dvelocity, dcurrent
