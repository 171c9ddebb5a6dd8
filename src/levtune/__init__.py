"""levtune: controller tuning for magnetic levitation actuators."""

__version__ = "0.1.0"

__all__ = ["LoopFigures", "analyse"]

_API = ("LoopFigures", "analyse")


def __getattr__(name):
    """``levtune.analyse`` / ``levtune.LoopFigures`` from ``levtune.api``, imported on first use
    (PEP 562), so that ``import levtune`` loads neither numpy's analysis code nor python-control."""
    if name in _API:
        from levtune import api

        return getattr(api, name)
    raise AttributeError(f"module 'levtune' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])
