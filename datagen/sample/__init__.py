"""Sampling: surface samples G_s, occupancy samples G_o, robust inside/outside labels, body features."""
