"""The SeSDF model: image and body encoders, distance encoding, SeSDF module, occupancy head, fusion."""

from sesdf.model.network import Encoded, Prediction, SeSDFNet, count_parameters

__all__ = ["Encoded", "Prediction", "SeSDFNet", "count_parameters"]
