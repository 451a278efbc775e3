"""Differentiable body-fit alignment and multi-view self-calibration."""
