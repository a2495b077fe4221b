"""The helicopter models, by name."""

from . import flapping_attitude, six_dof
from .model import ActuatorLimits, Model

MODELS: dict[str, Model] = {m.name: m for m in (flapping_attitude.MODEL, six_dof.MODEL)}


def get_model(name: str) -> Model:
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; known: {sorted(MODELS)}") from None


__all__ = ["MODELS", "ActuatorLimits", "Model", "get_model"]
