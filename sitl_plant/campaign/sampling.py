"""Per-sample draws of a campaign and the scenario each sample flies.

Sample ``i`` draws from its own generator, ``SeedSequence(campaign_seed, spawn_key=(i,))`` (the
``i``-th child of ``SeedSequence(campaign_seed).spawn``), so any sample can be drawn alone, in
any process, and gives the same values. The draws are applied to the scenario's TOML data
(``sample_scenario_data``): the true plant's parameters, the uncertainty scale, every
disturbance's amplitude, an extra seeded gust profile, the initial state, the reshaped bounds
and varied references (``variants``), and the scenario seed that drives every random
profile. The same data, written as TOML (``to_toml``), is what the SITL
mode's plant process loads, so in-process and SITL samples fly the same plant.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields

import numpy as np

from ..scenario import Scenario, scenario_from_data
from .spec import Campaign, Dist
from .variants import apply_variations, check_flyable, column

# per disturbance profile: the parameters that scale with its amplitude
_AMPLITUDE_KEYS = {"none": (), "constant": ("value",), "sinusoid": ("amplitude", "offset"),
                   "step": ("before", "after"), "gusts": ("rms",)}
_PAPER_PROFILES = ("cja2018", "ma2023")  # amplitude through their 'scale' parameter
FLYABLE_CHECK_S = 0.02  # a reshaped corridor must stay open at every such instant


@dataclass(frozen=True)
class Sample:
    """What sample ``index`` drew: ``values`` by column name (``scale``, ``param_<name>`` as a
    relative error, ``unc_scale``, ``x0_<state>`` as an offset, ``shape_<channel>_<key>`` and
    ``ref_<channel>_<key>``, see ``variants.column``) and the scenario seed."""

    index: int
    values: dict[str, float]
    scenario_seed: int


def sample_rng(campaign_seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(campaign_seed, spawn_key=(index,)))


def _draw(d: Dist, rng: np.random.Generator, index: int) -> float:
    if d.kind == "grid":
        return d.args[index % len(d.args)]
    if d.kind == "fixed":
        return d.args[0]
    if d.kind == "uniform":
        return float(rng.uniform(d.args[0], d.args[1]))
    return float(rng.normal(d.args[0], d.args[1]))


def draw_sample(c: Campaign, index: int) -> Sample:
    """Sample ``index``'s values, in a fixed order (parameters, uncertainty, scale, initial
    state, shape, reference, then the scenario seed) from its own generator."""
    if not 0 <= index < c.samples:
        raise ValueError(f"sample {index} is outside the campaign's 0..{c.samples - 1}")
    rng = sample_rng(c.seed, index)
    values = {f"param_{k}": _draw(d, rng, index) for k, d in c.params.items()}
    if c.uncertainty_scale is not None:
        values["unc_scale"] = _draw(c.uncertainty_scale, rng, index)
    if c.disturbance_scale is not None:
        values["scale"] = _draw(c.disturbance_scale, rng, index)
    values.update({f"x0_{k}": _draw(d, rng, index) for k, d in c.initial_state.items()})
    for kind, table in (("shape", c.shape), ("reference", c.reference)):
        values.update({column(kind, ch, key): _draw(var.dist, rng, index)
                       for ch, keys in table.items() for key, var in keys.items()})
    return Sample(index, values, int(rng.integers(0, 2**31 - 1)))


def _scaled(value, s: float):
    return [s * v for v in value] if isinstance(value, list) else s * value


def sample_scenario_data(c: Campaign, sample: Sample, nominal: Scenario) -> dict:
    """The scenario TOML data of ``sample`` (``nominal``: the campaign's scenario, unsampled)."""
    v = sample.values
    data = (apply_variations(c.scenario_data, c.shape, c.reference, v)
            if c.shape or c.reference else copy.deepcopy(c.scenario_data))
    sc = data["scenario"]
    sc["seed"] = sample.scenario_seed
    if c.duration_s is not None:
        sc["duration_s"] = c.duration_s
    plant = data.setdefault("plant", {})
    if c.params:
        base = {f.name: getattr(nominal.params, f.name) for f in fields(nominal.params)}
        plant["params"] = {**plant.get("params", {}),
                           **{k: base[k] * (1.0 + v[f"param_{k}"]) for k in c.params}}
    if "unc_scale" in v:
        plant["uncertainty_scale"] = v["unc_scale"]
    s = v.get("scale", 1.0)
    dist = [dict(tab) for tab in data.get("disturbance", [])]
    for tab in dist:
        prof = tab["profile"]
        if prof in _PAPER_PROFILES:
            tab["scale"] = s * tab.get("scale", 1.0)
        for key in _AMPLITUDE_KEYS.get(prof, ()):
            if key in tab:
                tab[key] = _scaled(tab[key], s)
    if c.gusts is not None:
        dist.append({"profile": "gusts", "rms": [s * r for r in c.gusts.rms],
                     "corner_radps": c.gusts.corner_radps, "n_modes": c.gusts.n_modes})
    if dist:
        data["disturbance"] = dist
    return data


def sample_scenario(c: Campaign, sample: Sample, nominal: Scenario) -> tuple[Scenario, dict]:
    """The scenario ``sample`` flies, and its TOML data. Initial-state offsets are added to
    the state the sampled plant starts in (its trim where the scenario sets no value). A
    reshaped corridor that closes is refused (ValueError)."""
    data = sample_scenario_data(c, sample, nominal)
    where = f"{c.source}: sample {sample.index}"
    sc = scenario_from_data(data, where)
    if c.shape:
        check_flyable(sc.trajectory, list(c.shape), c.duration_s or sc.duration_s,
                      FLYABLE_CHECK_S, where)
    if c.initial_state:
        init = data["plant"].setdefault("initial_state", {})
        for k in c.initial_state:
            init[k] = float(sc.x0[sc.model.state_names.index(k)]) + sample.values[f"x0_{k}"]
        sc = scenario_from_data(data, where)
    return sc, data


# ---- TOML writing (the subset scenario files use: tables, arrays of tables, inline tables)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write the non-finite number {v!r} to a scenario")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: dict) -> str:
    """TOML text that ``tomllib`` reads back as ``data``."""
    lines: list[str] = []

    def table(name: str, tab: dict, header: str) -> None:
        scalars = {k: x for k, x in tab.items() if not _is_table(x) and not _is_table_array(x)}
        if header:
            lines.append(header)
        lines.extend(f"{k} = {_value(x)}" for k, x in scalars.items())
        lines.append("")
        for k, x in tab.items():
            sub = f"{name}.{k}" if name else k
            if _is_table(x):
                table(sub, x, f"[{sub}]")
            elif _is_table_array(x):
                for item in x:
                    table(sub, item, f"[[{sub}]]")

    table("", data, "")
    return "\n".join(lines).lstrip("\n")


def _is_table(x) -> bool:
    return isinstance(x, dict)


def _is_table_array(x) -> bool:
    return isinstance(x, list) and bool(x) and all(isinstance(i, dict) for i in x)
