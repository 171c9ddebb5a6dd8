"""The output paths of a command, checked before any work (so a typo costs nothing)."""

from __future__ import annotations


def data_and_plot(data: tuple, plot: str | None, example: str, inputs) -> tuple:
    """(data path, plot path) or None for each not asked: ``data`` = (value, option, example) of
    the command's data file, ``plot`` the --plot value (``example`` its example name), checked
    by files.check_outputs (never one of ``inputs``), the plot's format too
    (report.plots.plot_format)."""
    from levtune.files import check_outputs

    data_path, plot_path = check_outputs(data, (plot, "--plot", example), inputs=inputs)
    if plot_path is not None:
        from levtune.report.plots import plot_format

        plot_format(plot_path)
    return data_path, plot_path
