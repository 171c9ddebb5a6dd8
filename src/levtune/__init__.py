"""levtune: controller tuning for magnetic levitation actuators."""

from levtune.version import __version__ as __version__

__all__ = ["LoopFigures", "analyse", "closed_loop", "design", "load_config", "loop_gain"]

_API = tuple(__all__)


def __getattr__(name):
    """The notebook API (``levtune.api``: load_config, design, loop_gain, closed_loop, analyse,
    LoopFigures), imported on first use
    (PEP 562), so that ``import levtune`` loads neither numpy's analysis code nor python-control."""
    if name in _API:
        from levtune import api

        return getattr(api, name)
    raise AttributeError(f"module 'levtune' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])
