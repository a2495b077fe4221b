"""Controllers by name, for each model they are designed for (model names are the simulator's,
as strings: the autopilot never imports the simulator). A controller whose gains are parameters
(``gain_view``, ``gain_params.py``) is built with the gains of ``params`` when given."""

from __future__ import annotations

from typing import Any, Callable, Mapping

from autopilot.param_views import ParamReader

from .base import Controller
from .backstepping import BacksteppingController
from .gain_params import LiveGains
from .hover import FlappingHoverController, SixDofHoverController
from .ppc_nn import PpcNnController
from .ppc_nn_6dof import PpcNn6DofController
from .ppc_nn_sat import PpcNnSatController
from .safe_sodo import VARIANTS as SAFE_SODO_VARIANTS
from .safe_sodo import SafeSodoController
from .safe_sodo_sat import SafeSodoSatController

_FACTORIES: dict[tuple[str, str], Callable[[], Controller]] = {
    ("hover", "flapping_attitude"): FlappingHoverController,
    ("hover", "six_dof"): SixDofHoverController,
    ("ppc_nn", "flapping_attitude"): PpcNnController,
    ("ppc_nn", "six_dof"): PpcNn6DofController,
    ("ppc_nn_sat", "flapping_attitude"): PpcNnSatController,
    ("backstepping", "flapping_attitude"): BacksteppingController,
    **{(name, "six_dof"): (lambda gains=gains: SafeSodoController(gains()))
       for name, gains in SAFE_SODO_VARIANTS.items()},
    ("safe_sodo_sat", "six_dof"): SafeSodoSatController,
}


def registered() -> list[tuple[str, str]]:
    """Every (controller name, model name) pair."""
    return sorted(_FACTORIES)


def controller_names(model_name: str) -> list[str]:
    return sorted(name for name, model in _FACTORIES if model == model_name)


def make_controller(name: str, model_name: str,
                    params: Mapping[str, Any] | None = None) -> Controller:
    """A fresh controller ``name`` for the model ``model_name`` (ValueError if none), with its
    gain parameters' values from ``params`` (a ``ParamStore``, a ``ParamReader`` or a mapping;
    None: the table's defaults, the papers' values)."""
    try:
        ctrl = _FACTORIES[(name, model_name)]()
    except KeyError:
        raise ValueError(f"no controller {name!r} for model {model_name!r}; available: "
                         f"{controller_names(model_name)}") from None
    if params is not None:
        LiveGains(ctrl, params if isinstance(params, ParamReader) else ParamReader(params))
    return ctrl
