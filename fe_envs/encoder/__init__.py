"""The function encoder: basis functions learned from data, coefficients, training and persistence."""

from fe_envs.encoder.model import FunctionEncoder
from fe_envs.encoder.streaming import StreamingCoefficients

__all__ = ["FunctionEncoder", "StreamingCoefficients"]
