"""Commissioning: measurements taken on the running rig held against the loop as run (model (c)).

``frf_data`` reads and writes measured frequency responses (CSV); ``frf`` compares one with the
model's response at the measured frequencies. Pure but for the CSV writer's atomic file write.
"""
