"""Actuator models: force, inductance and the operating point they linearise at."""
