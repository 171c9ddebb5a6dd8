"""Figures: the pole-zero map of a K_c sweep (paper 000 Fig. 11) and the plots of a design
(loop-gain Bode diagram with margins, sensitivity with Ms, gap-step responses).

matplotlib (about 0.5 s to import) is imported inside the functions that draw, never at module
level, so that commands without ``--plot`` never load it (DESIGN.md "Fast start"). Figures have a
fixed size in pixels (no tight bounding box) and are written atomically; SVG output carries no
date and fixed element ids, so the same input gives the same file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from levtune.errors import ConfigError

FORMATS = {".png": "png", ".svg": "svg"}
DPI = 100
POLE_ZERO_SIZE = (8.0, 6.0)
"""Inches; at DPI that is 800 x 600 px (PNG) or 576 x 432 pt (SVG)."""
DESIGN_SIZE = (12.0, 9.0)
"""Inches; 1200 x 900 px (PNG) or 864 x 648 pt (SVG)."""


def plot_format(path) -> str:
    """'png' or 'svg' from the file extension; ConfigError for anything else (checked before any
    computation, so a typo costs nothing)."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"plot file must end in .png or .svg, got {str(path)!r}", key="--plot")
    return FORMATS[suffix]


def agg_pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    matplotlib.rcParams["svg.hashsalt"] = "levtune"
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> None:
    from levtune.files import open_atomic

    fmt = plot_format(path)
    metadata = {"Date": None} if fmt == "svg" else {}
    try:
        with open_atomic(Path(path), binary=True) as handle:
            fig.savefig(handle, format=fmt, dpi=DPI, metadata=metadata)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


# ---------------------------------------------------------------------------------------------
# Pole-zero map of a K_c sweep


def pole_zero_map(kc, poles, zeros, path, *, marks=(), zeros_fixed=True, title="") -> None:
    """Pole-zero map of corrected Eq. (40) over K_c, like paper 000 Fig. 11.

    kc (n,) [-]; poles (n, 3), zeros (n, 2) complex [rad/s]; marks: (label, poles) pairs drawn as
    labelled markers (the poles at the stability limit and where the pair turns real). Poles are
    coloured by K_c with a colour bar; zeros are open circles (drawn once when fixed).
    """
    plt = agg_pyplot()
    kc = np.asarray(kc, dtype=float)
    poles = np.asarray(poles, dtype=complex)
    zeros = np.asarray(zeros, dtype=complex)
    fig, ax = plt.subplots(figsize=POLE_ZERO_SIZE, dpi=DPI, layout="constrained")
    size = 60 if kc.size <= 20 else (20 if kc.size <= 200 else 4)

    from matplotlib.colors import Normalize

    cmap = plt.get_cmap("viridis")
    finite_kc = kc[np.isfinite(kc)]
    norm = Normalize(vmin=float(finite_kc.min()), vmax=float(finite_kc.max()) if finite_kc.size else 1.0)
    ok = np.isfinite(poles)
    colour = np.broadcast_to(kc[:, None], poles.shape)
    points = ax.scatter(poles.real[ok], poles.imag[ok], c=colour[ok], cmap=cmap, norm=norm, marker="x",
                        s=size, linewidths=1.5, label="poles", zorder=3)
    bar = fig.colorbar(points, ax=ax)
    bar.set_label("K_c  (c = K_c k_δ)  [-]")

    if zeros_fixed:
        z = zeros[0][np.isfinite(zeros[0])] if zeros.size else zeros.reshape(-1)
        ax.scatter(z.real, z.imag, facecolors="none", edgecolors="k", marker="o", s=80,
                   label="zeros (fixed: T_V, T_N held)", zorder=4)
    else:
        zok = np.isfinite(zeros)
        zcol = np.broadcast_to(kc[:, None], zeros.shape)[zok]
        ax.scatter(zeros.real[zok], zeros.imag[zok], facecolors="none", edgecolors=cmap(norm(zcol)),
                   marker="o", s=size * 1.5, label="zeros (move: T_V, T_N retuned)", zorder=3)

    for (label, marked), style in zip(marks, ("D", "s", "^", "v")):
        marked = np.asarray(marked, dtype=complex)
        marked = marked[np.isfinite(marked)]
        ax.scatter(marked.real, marked.imag, marker=style, s=70, facecolors="none",
                   edgecolors="tab:red" if style == "D" else "tab:orange", linewidths=1.5,
                   label=label, zorder=5)

    ax.axvline(0.0, color="tab:red", linewidth=1.2, label="imaginary axis: stability boundary")
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    left, right = ax.get_xlim()
    span = max(right - left, 1.0)
    right = max(right, 0.08 * span)
    ax.set_xlim(left, right)
    ax.axvspan(0.0, right, color="tab:red", alpha=0.06, label="unstable half-plane")
    ax.set_xlabel("Re s  [rad/s]")
    ax.set_ylabel("Im s  [rad/s]")
    ax.set_title(title or "Pole-zero map of corrected Eq. 40", fontsize=10)
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    save_figure(fig, path)


# ---------------------------------------------------------------------------------------------
# Plots of a design


def check_step(design, step: float) -> None:
    """A gap step must be finite, non-zero and end inside gap_range (ConfigError otherwise)."""
    low, high = design.config.actuator.gap_range
    x0 = design.operating_point.gap
    if not (math.isfinite(step) and step != 0.0):
        raise ConfigError(f"gap step must be a non-zero number of metres, got {step:g}", key="--step")
    if not low <= x0 + step <= high:
        raise ConfigError(
            f"a step of {step * 1e3:g} mm from the {x0 * 1e3:g} mm design gap ends outside gap_range "
            f"[{low * 1e3:g}, {high * 1e3:g}] mm", key="--step")


def as_run_loop_model(design):
    """The LoopModel that ``design.closed_loop`` analysed: the paper cascade's as-run model, or
    the thesis loop's (gains is None for the thesis kinds)."""
    from levtune.loop import assembly

    return assembly.as_run_model(design.loop_parts)


def _phase_crossings(model, omega, L):
    """Frequencies [rad/s] where L(jw) is real and negative (phase -180 deg), refined by bisection."""
    im = L.imag
    idx = np.flatnonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & (L.real[:-1] < 0))
    lo, hi = omega[idx], omega[idx + 1]
    s_lo = np.sign(im[idx])
    for _ in range(50):
        mid = np.sqrt(lo * hi)
        s_mid = np.sign(model.loop_gain(mid).imag)
        left = s_mid == s_lo
        lo, hi = np.where(left, mid, lo), np.where(left, hi, mid)
    return np.sqrt(lo * hi)


def design_plots(design, path, step: float = 1e-4) -> None:
    """``levtune design --plot``: as-run loop gain (Bode, gain and phase margins marked), |S| with
    Ms, and the gap, current and voltage responses to a gap set-point step of ``step`` [m]
    (``levtune.simulation.linear.gap_step``: the reference controllers with their clamps, as run)."""
    check_step(design, step)
    plot_format(path)
    a = design.closed_loop
    model = as_run_loop_model(design)
    omega = np.geomspace(2 * np.pi * 0.1, np.pi / model.dt * (1 - 1e-9), 3000)
    L = model.loop_gain(omega)
    f = omega / (2 * np.pi)
    mag_db = 20 * np.log10(np.abs(L))
    phase = np.degrees(np.unwrap(np.angle(L)))
    if np.isfinite(a.crossover):  # put the crossover's phase at -180 + PM
        at_wc = np.interp(np.log(a.crossover), np.log(omega), phase)
        phase += 360.0 * np.round((-180.0 + a.phase_margin_deg - at_wc) / 360.0)
    sens = np.abs(1.0 / (1.0 + L))
    sens_iso = np.abs(1.0 / model.polynomials.at_sensor().one_plus_loop_gain(omega)).ravel()
    from levtune.simulation.linear import gap_step

    response = gap_step(design, step)

    plt = agg_pyplot()
    fig = plt.figure(figsize=DESIGN_SIZE, dpi=DPI, layout="constrained")
    grid = fig.add_gridspec(6, 2)
    ax_mag = fig.add_subplot(grid[0:2, 0])
    ax_ph = fig.add_subplot(grid[2:4, 0], sharex=ax_mag)
    ax_s = fig.add_subplot(grid[4:6, 0], sharex=ax_mag)
    ax_gap = fig.add_subplot(grid[0:3, 1])
    ax_cur = fig.add_subplot(grid[3:6, 1], sharex=ax_gap)
    name = design.config.actuator.name
    gap = design.gap_loop
    if gap is not None and gap.pid is not None:
        what = f"K_c = {gap.pid.kc:g}"
    else:
        what = f"gap loop {gap.method}" if gap is not None else design.kind
    fig.suptitle(f"{name}: as-run model (c) — sampled at {model.dt * 1e3:g} ms, {what}", fontsize=11)

    ax_mag.semilogx(f, mag_db, color="tab:blue", label="|L| (loop broken at the PID output)")
    ax_mag.axhline(0.0, color="0.5", linewidth=0.8)
    ax_mag.set_ylabel("|L|  [dB]")
    ax_mag.set_title("Loop gain L(jω) as run", fontsize=10)
    ax_ph.semilogx(f, phase, color="tab:blue")
    ax_ph.axhline(-180.0, color="0.5", linewidth=0.8)
    ax_ph.set_ylabel("∠L  [deg]")
    box = dict(boxstyle="round", facecolor="white", alpha=0.85, edgecolor="0.7")
    margin_text = []
    if np.isfinite(a.crossover):
        fc = a.crossover / (2 * np.pi)
        for ax in (ax_mag, ax_ph):
            ax.axvline(fc, color="tab:green", linestyle=":", linewidth=1)
        ax_ph.annotate("", xy=(fc, -180.0), xytext=(fc, -180.0 + a.phase_margin_deg),
                       arrowprops=dict(arrowstyle="<->", color="tab:green"))
        ax_ph.plot([fc], [-180.0 + a.phase_margin_deg], "o", color="tab:green", markersize=4)
        ax_ph.text(0.02, 0.05, f"PM {a.phase_margin_deg:.1f}° @ {fc:.3g} Hz (gain crossover)",
                   transform=ax_ph.transAxes, color="tab:green", fontsize=9, bbox=box)
    # Gain margins: where the phase is -180 deg and |L| = 1/k for the destabilising gain factor
    # k (loops.gain_interval); the lower one of an open-loop unstable plant may sit at w -> 0.
    candidates = np.concatenate([_phase_crossings(model, omega, L), omega[:1]])
    levels = np.abs(model.loop_gain(candidates))
    lower, upper = a.gain_interval
    for k, label, colour in ((upper, f"GM upper {a.gain_margin_upper_db:.2f} dB", "tab:red"),
                             (lower, f"GM lower {a.gain_margin_lower_db:.2f} dB", "tab:purple")):
        if not (np.isfinite(k) and k > 0):
            margin_text.append((f"{label} (none)", colour))
            continue
        j = int(np.argmin(np.abs(np.log(levels * k))))
        if abs(np.log(levels[j] * k)) > 0.05:  # not found on the grid: state it, mark nothing
            margin_text.append((label, colour))
            continue
        fg = candidates[j] / (2 * np.pi)
        level = 20 * np.log10(levels[j])
        ax_mag.annotate("", xy=(fg, 0.0), xytext=(fg, level),
                        arrowprops=dict(arrowstyle="<->", color=colour))
        ax_mag.plot([fg], [level], "o", color=colour, markersize=4)
        ax_ph.plot([fg], [-180.0], "o", color=colour, markersize=4)
        where = "w -> 0" if j == candidates.size - 1 else f"{fg:.3g} Hz"
        margin_text.append((f"{label} @ {where}", colour))
    for i, (text, colour) in enumerate(margin_text):
        ax_mag.text(0.02, 0.05 + 0.11 * i, text, transform=ax_mag.transAxes, color=colour, fontsize=9,
                    bbox=box)

    ax_s.semilogx(f, sens, color="tab:blue", label="|S| = |1/(1 + L)|, loop cut at the command")
    ax_s.semilogx(f, sens_iso, color="tab:orange", linewidth=1.0,
                  label="|S| at the gap sensor, (y + d)/d (ISO 14839-3)")
    texts = []
    if np.isfinite(a.peak_sensitivity):
        fs = a.peak_sensitivity_freq / (2 * np.pi)
        ax_s.plot([fs], [a.peak_sensitivity], "o", color="tab:blue")
        texts.append((f"Ms {a.peak_sensitivity:.2f} @ {fs:.3g} Hz (loop cut at the command)", "tab:blue"))
    if np.isfinite(a.iso_peak_sensitivity):
        fs = a.iso_peak_sensitivity_freq / (2 * np.pi)
        ax_s.plot([fs], [a.iso_peak_sensitivity], "o", color="tab:red")
        ax_s.axhline(a.iso_peak_sensitivity, color="tab:red", linestyle="--", linewidth=0.8)
        texts.append((f"Ms {a.iso_peak_sensitivity:.2f} @ {fs:.3g} Hz at the gap sensor (ISO 14839-3 zone "
                      f"{a.iso14839_zone})", "tab:red"))
    for i, (text, colour) in enumerate(texts):
        ax_s.text(0.02, 0.9 - 0.14 * i, text, transform=ax_s.transAxes, color=colour, fontsize=9,
                  va="top", bbox=box)
    for limit, zone in ((3.0, "A/B"), (4.0, "B/C")):
        ax_s.axhline(limit, color="0.6", linestyle=":", linewidth=0.8)
        ax_s.text(f[-1], limit, f"zone {zone} ", color="0.4", fontsize=7, ha="right", va="bottom")
    ax_s.set_ylim(0.0, max(np.nanmax(sens), np.nanmax(sens_iso), 4.0) * 1.25)
    ax_s.set_ylabel("|S|  [-]")
    ax_s.set_xlabel("frequency  [Hz]")
    ax_s.legend(loc="lower right", fontsize=8)
    for ax in (ax_mag, ax_ph, ax_s):
        ax.grid(True, which="both", linewidth=0.3, alpha=0.5)

    r = response
    ax_gap.plot(r.t, r.gap * 1e3, color="tab:blue", label="gap")
    ax_gap.plot(r.t, r.gap_ref * 1e3, color="k", linestyle="--", linewidth=0.8, label="gap set point")
    ax_gap.set_ylabel("air gap  [mm]")
    ax_gap.set_title(f"Gap set-point step of {step * 1e3:+g} mm, simulated as run (reference controllers)",
                     fontsize=10)
    ax_gap.legend(loc="best", fontsize=8)
    ax_cur.step(r.t, r.current, where="post", color="tab:orange", label="coil current")
    ax_cur.step(r.t, r.i_ref, where="post", color="k", linestyle="--", linewidth=0.8,
                label="current reference (PID output)")
    handles = ax_cur.get_legend_handles_labels()[0]
    if r.voltage is not None:
        twin = ax_cur.twinx()
        handles += twin.step(r.t, r.voltage, where="post", color="tab:gray", linewidth=0.6,
                             label="coil voltage (right axis)")
        twin.set_ylabel("voltage  [V]")
    ax_cur.set_ylabel("current  [A]")
    ax_cur.set_xlabel("time  [s]")
    ax_cur.legend(handles=handles, loc="best", fontsize=8)
    for ax in (ax_gap, ax_cur):
        ax.grid(True, linewidth=0.3, alpha=0.5)
    save_figure(fig, path)
