"""Gain scheduling over the air gap: the table of designs, its frozen-point analysis, the scheduled controller and its simulation."""
