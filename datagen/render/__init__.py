"""Rendering: cameras (one convention), recipes, per-view variation, Mitsuba 3 and pyrender back ends."""
