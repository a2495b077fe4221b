"""Controllers by name, for each model they are designed for (model names are the simulator's,
as strings: the autopilot never imports the simulator). A controller whose gains are parameters
(``gain_view``, ``gain_params.py``) is built with the gains of ``params`` when given."""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping

from autopilot.param_views import ParamReader

from .base import Controller
from .gain_params import LiveGains
from .safe_sodo import VARIANTS as SAFE_SODO_VARIANTS
from .safe_sodo import SafeSodoController


def _lazy(module: str, cls: str) -> Callable[[], Controller]:
    """``cls()`` of ``autopilot.control.<module>``, imported at the first call: a process
    loads only the controllers it makes (each module defines numba kernels; importing all of
    them cost the autopilot's start-up about 0.3 s and 6 MB)."""
    def make() -> Controller:
        return getattr(importlib.import_module(f"{__package__}.{module}"), cls)()
    return make


_FACTORIES: dict[tuple[str, str], Callable[[], Controller]] = {
    ("hover", "flapping_attitude"): _lazy("hover", "FlappingHoverController"),
    ("hover", "six_dof"): _lazy("hover", "SixDofHoverController"),
    ("ppc_nn", "flapping_attitude"): _lazy("ppc_nn", "PpcNnController"),
    ("ppc_nn", "six_dof"): _lazy("ppc_nn_6dof", "PpcNn6DofController"),
    ("ppc_nn_sat", "flapping_attitude"): _lazy("ppc_nn_sat", "PpcNnSatController"),
    ("backstepping", "flapping_attitude"): _lazy("backstepping", "BacksteppingController"),
    **{(name, "six_dof"): (lambda gains=gains: SafeSodoController(gains()))
       for name, gains in SAFE_SODO_VARIANTS.items()},
    ("safe_sodo_sat", "six_dof"): _lazy("safe_sodo_sat", "SafeSodoSatController"),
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
