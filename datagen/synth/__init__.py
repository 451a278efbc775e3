"""Synthetic clothed humans: ANNY bodies, procedural garments and textures, optional scan defects."""
