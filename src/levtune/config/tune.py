"""[tune]: what ``levtune tune`` searches and what it optimises.

The free parameters are the config's own keys, each with its bounds; the values are read as the
key itself reads them (units included) when the tune runs, since a key's meaning depends on the
section it names (``tuning.parameters``).
"""


from typing import Annotated, Literal

from pydantic import Field

from levtune.config.fields import Number, Section

OBJECTIVES = ("peak_sensitivity", "phase_margin", "disk_margin", "disturbance_rejection", "gap_noise")
"""What tune optimises inside the feasible set: the worst-case peak sensitivity Ms (minimised),
the worst-case phase margin or symmetric disk margin (maximised), the IAE of the gap after a
step force of 10 % of the weight at the nominal point, or the gap's noise std from [sensors]
noise at the nominal point (minimised)."""


class Tune(Section):
    """[tune]: the search of ``levtune tune``. Without ``bounds`` the parameters of the config's
    controller kinds are free within default bounds around the closed-form design (docs/tune.md)."""

    objective: Literal["peak_sensitivity", "phase_margin", "disk_margin", "disturbance_rejection", "gap_noise"] = Field(
        "peak_sensitivity", description=(
            "what is optimised once every requirement holds: the worst-case Ms (minimised; the "
            "default: robustness to every plant change at once, the ISO 14839-3 figure), the "
            "worst-case phase margin or the worst-case disk margin (maximised), "
            "\"disturbance_rejection\" (the IAE of the gap after a step force of 10 % of the "
            "weight at the nominal point, minimised) or \"gap_noise\" (the gap's noise std from "
            "[sensors] noise at the nominal point, minimised)"))
    bounds: dict[str, list[float | str]] = Field(default_factory=dict, description=(
        "free parameters: config key -> [low, high] in the key's own units (\"gap_loop.kc\" = "
        "[2.5, 8]); a sample_time key lists the offered periods instead (\"gap_loop.sample_time\" "
        "= [\"1 ms\", \"500 us\"])"))
    population: Annotated[int, Number(ge=4, le=512)] = Field(16, description="candidates per generation [-]")
    generations: Annotated[int, Number(ge=1, le=2000)] = Field(40, description="CMA-ES generations per round [-]")
    rounds: Annotated[int, Number(ge=1, le=20)] = Field(
        4, description="rounds of adding the worst envelope point and searching again [-]")
