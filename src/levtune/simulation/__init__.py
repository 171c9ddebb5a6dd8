"""Sampled-data simulation of the loop with the reference controllers."""
