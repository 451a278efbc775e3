"""Sampling: surface samples G_s, occupancy samples G_o, robust inside/outside labels, body features, and
the perturbed body-fit copies a bake can add (sampling needs them without importing the fitter)."""
