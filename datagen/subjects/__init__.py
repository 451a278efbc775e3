"""Subjects: one person = a clothed scan + its body-model fit, in the canonical frame."""

from datagen.subjects.record import BodyFit, ScanMesh, Subject

__all__ = ["BodyFit", "ScanMesh", "Subject"]
