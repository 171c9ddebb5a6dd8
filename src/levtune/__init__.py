"""levtune: controller tuning for magnetic levitation actuators."""

__version__ = "0.1.0"
