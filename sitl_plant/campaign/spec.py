"""Campaign files: TOML under ``campaigns/``, validated on load into a ``Campaign``.

A campaign names a scenario, the controllers to compare, the distributions to sample (relative
parameter errors of the true plant, a disturbance amplitude scale, seeded random gusts, initial
state spreads), the number of samples, the metrics and the output directory. Loading either
returns a complete ``Campaign`` or raises ``CampaignError`` naming the file, the key and what was
expected; nothing is half-loaded.

The scenario's TOML data is embedded in the ``Campaign`` (it travels to worker processes and Dask
workers, which need no file of ours), and ``fingerprint`` identifies the campaign and its
scenario, so that results on disk are never mixed with another campaign's.

Format (see ``campaigns/smoke.toml``)::

    [campaign]
    name = "smoke"                 # required
    scenario = "ma2023_cave"       # a shipped scenario name, or a path relative to this file
    controllers = ["safe_sodo"]    # registry names for the scenario's model
    samples = 64
    seed = 1                       # campaign seed: every sample's seed derives from it
    duration_s = 2.0               # optional: shorter than the scenario's
    chunk_size = 16                # samples per Parquet chunk (and per vectorized batch)
    output = "out/smoke"           # optional: default "campaign_out/<name>"

    [params.mass_kg]               # relative error of the true plant: p = p_nom (1 + draw)
    dist = "uniform"               # uniform (lo, hi) | normal (mean, std) | grid (values) | fixed (value)
    lo = -0.1
    hi = 0.1

    [uncertainty_scale]            # models with an uncertainty set (2018): its scale, a draw
    [disturbance.scale]            # multiplies every disturbance of the scenario (and the gusts)
    [disturbance.gusts]            # seeded gusts added per sample: rms (per channel), corner_radps
    [initial_state.pos_e_m]        # added to the scenario's initial state

    [metrics]
    transient_s = 5.0              # RMS errors are taken after this
    settling_band = { pos_d_m = 0.2 }   # per referenced channel (default 5 % of its range, or 0.1)

    [shape.pos_d_m]                # reshaped bounds, per sample (``variants``): a corridor's
    gap = { dist = "uniform", lo = -0.33, hi = 0.0 }             # height/width, relative
    center_s = { dist = "uniform", lo = -5, hi = 5, change = "add" }  # any term parameter
    [reference.pos_e_m]            # varied reference terms, the same way
    amplitude = { dist = "uniform", lo = -0.2, hi = 0.2 }

    [loss]                         # when the aircraft is lost (the member stops, its row says why)
    max_tilt_deg = 60.0            # roll or pitch beyond this (default 60)
    ground_contact = true          # down position at the ground after being airborne (default)

``controllers = "all"`` takes every controller the registry has for the scenario's model.

Several scenarios in one file: ``[[set]]`` tables, each with ``name``, ``scenario``,
``controllers`` and optionally ``samples``, ``seed``, ``duration_s`` and its own ``params``,
``uncertainty_scale``, ``disturbance``, ``initial_state``, ``metrics``, ``shape``,
``reference``, ``loss`` tables; a table at the top level is every set's default (a set's own
table of the same name replaces it whole). ``load_campaigns`` gives one ``Campaign`` per set,
named ``<name>.<set>``, writing to ``<output>/<set>``, with the seed ``seed + i`` for the
i-th set unless it gives its own; ``load_campaign`` loads files without sets (see
``campaigns/robustness.toml``).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from autopilot.control.registry import controller_names
from autopilot.mavlink.scenario_file import find_scenario, read_toml, scenario_names
from autopilot.mavlink.spec_check import check_keys, number

from ..scenario import ScenarioError, load_scenario
from .variants import GAP, Variation, check_variation

DISTRIBUTIONS = {"uniform": ("lo", "hi"), "normal": ("mean", "std"), "grid": ("values",),
                 "fixed": ("value",)}


class CampaignError(ValueError):
    """A campaign file is invalid; the message names the file, the key and the expectation."""


@dataclass(frozen=True)
class Dist:
    """A scalar distribution. ``grid`` is deterministic: sample ``i`` takes ``values[i % n]``
    (stratified levels, e.g. disturbance scales); the others draw from the sample's generator."""

    kind: str
    args: tuple[float, ...]

    def describe(self) -> str:
        names = DISTRIBUTIONS[self.kind]
        if self.kind == "grid":
            return f"grid{list(self.args)}"
        return f"{self.kind}(" + ", ".join(f"{n}={a:g}" for n, a in zip(names, self.args)) + ")"


@dataclass(frozen=True)
class Gusts:
    rms: tuple[float, ...]
    corner_radps: float
    n_modes: int = 16


@dataclass(frozen=True)
class Metrics:
    transient_s: float = 5.0
    settling_band: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Loss:
    """When a member counts as a lost aircraft and stops (besides a non-finite state, a bad
    command and a controller error, always losses): roll or pitch beyond ``max_tilt_deg``;
    with ``ground_contact``, the ground reached in flight (``simulate.LossCheck``)."""

    max_tilt_deg: float = 60.0
    ground_contact: bool = True


@dataclass(frozen=True)
class Campaign:
    """A loaded, validated campaign (see the module docstring)."""

    name: str
    source: str
    scenario_name: str
    scenario_data: dict  # the scenario file's TOML data, as loaded
    controllers: tuple[str, ...]
    samples: int
    seed: int
    duration_s: float | None
    chunk_size: int
    output: str
    params: dict[str, Dist]
    uncertainty_scale: Dist | None
    disturbance_scale: Dist | None
    gusts: Gusts | None
    initial_state: dict[str, Dist]
    metrics: Metrics
    description: str = ""
    shape: dict[str, dict[str, Variation]] = field(default_factory=dict)
    reference: dict[str, dict[str, Variation]] = field(default_factory=dict)
    loss: Loss = field(default_factory=Loss)
    set_name: str = ""  # the [[set]] it came from, or "" (a file without sets)

    @property
    def n_chunks(self) -> int:
        return -(-self.samples // self.chunk_size)

    def chunk_samples(self, chunk: int) -> range:
        return range(chunk * self.chunk_size, min(self.samples, (chunk + 1) * self.chunk_size))

    @property
    def fingerprint(self) -> str:
        """What makes two campaigns' results the same (everything but the output path)."""
        def plain(v):
            if isinstance(v, (Dist, Gusts, Metrics, Variation, Loss)):
                return {f.name: plain(getattr(v, f.name)) for f in fields(v)}
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [plain(x) for x in v]
            return v
        keep = {f.name: plain(getattr(self, f.name)) for f in fields(self)
                if f.name not in ("source", "output", "description", "set_name")}
        return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def _fail(msg: str):
    raise CampaignError(msg)


def _num(value, where, positive=False) -> float:
    try:
        return number(value, where, positive)
    except ValueError as exc:
        raise CampaignError(str(exc)) from None


def _keys(table, where, required, optional=()):
    try:
        check_keys(table, where, required, optional)
    except ValueError as exc:
        raise CampaignError(str(exc)) from None


def _int(value, where, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _fail(f"{where}: expected an integer >= {lo}, got {value!r}")
    return value


def _dist(table, where) -> Dist:
    if not isinstance(table, dict) or "dist" not in table:
        _fail(f"{where}: expected a table with 'dist' = one of {sorted(DISTRIBUTIONS)}, "
              f"got {table!r}")
    kind = table["dist"]
    if kind not in DISTRIBUTIONS:
        _fail(f"{where}.dist: {kind!r} is not one of {sorted(DISTRIBUTIONS)}")
    names = DISTRIBUTIONS[kind]
    _keys(table, where, {"dist", *names})
    if kind == "grid":
        values = table["values"]
        if not isinstance(values, list) or not values:
            _fail(f"{where}.values: expected a non-empty list of numbers, got {values!r}")
        return Dist(kind, tuple(_num(v, f"{where}.values[{i}]") for i, v in enumerate(values)))
    args = tuple(_num(table[n], f"{where}.{n}") for n in names)
    if kind == "uniform" and not args[0] <= args[1]:
        _fail(f"{where}: expected lo <= hi, got lo={args[0]}, hi={args[1]}")
    if kind == "normal" and args[1] < 0:
        _fail(f"{where}.std: expected a non-negative number, got {args[1]}")
    return Dist(kind, args)


def _scenario_file(name: str, campaign_path: Path, where: str) -> Path:
    """A ``.toml`` path (relative to the campaign file), else a shipped scenario's name
    (``scenario_file.find_scenario``)."""
    as_path = Path(name)
    if as_path.suffix == ".toml":
        path = as_path if as_path.is_absolute() else campaign_path.parent / as_path
        if path.is_file():
            return path
        _fail(f"{where}: no scenario {name!r} ({path} does not exist; shipped scenarios: "
              f"{scenario_names()})")
    try:
        return find_scenario(name)
    except ScenarioError as exc:
        _fail(f"{where}: no scenario {name!r} ({exc})")


SET_KEYS = ({"name", "scenario", "controllers"}, {"samples", "seed", "duration_s"})
TABLES = ("params", "uncertainty_scale", "disturbance", "initial_state", "metrics", "shape",
          "reference", "loss")


def _read(path: Path) -> dict:
    if not path.is_file():
        _fail(f"{path}: no such campaign file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from None


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign file without ``[[set]]`` tables (see the module
    docstring; ``load_campaigns`` loads either kind)."""
    path = Path(path)
    data = _read(path)
    if "set" in data:
        names = [s.get("name") for s in data["set"]] if isinstance(data["set"], list) else []
        _fail(f"{path}: holds several scenarios ([[set]] {names}): load it with "
              f"load_campaigns")
    return _campaign_from_data(data, path, "")


def load_campaigns(path: str | Path) -> list[Campaign]:
    """The campaigns of a file: one per ``[[set]]`` table, or the file's one campaign."""
    path = Path(path)
    data = _read(path)
    if "set" not in data:
        return [_campaign_from_data(data, path, "")]
    src = str(path)
    _keys(data, src, {"campaign", "set"}, set(TABLES))
    top = data["campaign"]
    _keys(top, f"{src}: campaign", {"name"},
          {"samples", "seed", "chunk_size", "output", "description"})
    sets = data["set"]
    if not isinstance(sets, list) or not sets:
        _fail(f"{src}: set: expected [[set]] tables, got {sets!r}")
    out, seen = [], set()
    for i, st in enumerate(sets):
        label = f"set[{i}]"
        _keys(st, f"{src}: {label}", SET_KEYS[0], SET_KEYS[1] | set(TABLES))
        name = st["name"]
        if not isinstance(name, str) or not name or not name.replace("_", "").isalnum():
            _fail(f"{src}: {label}.name: expected a name of letters, digits and '_', got "
                  f"{name!r}")
        if name in seen:
            _fail(f"{src}: {label}.name: set {name!r} is named twice")
        seen.add(name)
        if "samples" not in st and "samples" not in top:
            _fail(f"{src}: {label}: missing key(s) ['samples'] (here or in [campaign])")
        camp = {**{k: v for k, v in top.items() if k != "output"},
                "seed": top.get("seed", 0) + i,  # sets draw independently
                **{k: st[k] for k in ("scenario", "controllers", "samples", "seed",
                                      "duration_s") if k in st},
                "name": f"{top['name']}.{name}",
                "output": f"{top.get('output', 'campaign_out/' + str(top['name']))}/{name}"}
        one = {"campaign": camp, **{k: data[k] for k in TABLES if k in data},
               **{k: st[k] for k in TABLES if k in st}}
        out.append(_campaign_from_data(one, path, f"{label} ({name}): ", set_name=name))
    return out


def _controllers(ctrls, model_name: str, w: str) -> tuple[str, ...]:
    known = controller_names(model_name)
    if ctrls == "all":
        return tuple(known)
    if not isinstance(ctrls, list) or not ctrls or not all(isinstance(x, str) for x in ctrls):
        _fail(f"{w}.controllers: expected \"all\" or a non-empty list of controller names, "
              f"got {ctrls!r}")
    for i, ctrl in enumerate(ctrls):
        if ctrl not in known:
            _fail(f"{w}.controllers[{i}]: no controller {ctrl!r} for model {model_name!r}; "
                  f"available: {known}")
    if len(set(ctrls)) != len(ctrls):
        _fail(f"{w}.controllers: a controller is listed twice: {ctrls}")
    return tuple(ctrls)


def _variations(data: dict, kind: str, names, scenario_data: dict, w: str
                ) -> dict[str, dict[str, Variation]]:
    """``[shape.<ch>]`` / ``[reference.<ch>]``: per channel, per key a draw and its change."""
    tab = data.get(kind, {})
    _keys(tab, f"{w}{kind}", set(), set(names))
    out = {}
    for ch, keys in tab.items():
        wc = f"{w}{kind}.{ch}"
        if not isinstance(keys, dict) or not keys:
            _fail(f"{wc}: expected a table of term parameters, each a distribution")
        out[ch] = {}
        for key, d in keys.items():
            if not isinstance(d, dict):
                _fail(f"{wc}.{key}: expected a distribution table, got {d!r}")
            change = d.get("change", "relative")
            try:
                check_variation(kind, ch, key, change, scenario_data, f"{wc}.{key}")
            except ValueError as exc:
                raise CampaignError(str(exc)) from None
            if kind == "reference" and key == GAP:
                _fail(f"{wc}.gap: 'gap' reshapes bounds ([shape.<channel>]), not references")
            out[ch][key] = Variation(_dist({k: v for k, v in d.items() if k != "change"},
                                           f"{wc}.{key}"), change)
    return out


def _loss(data: dict, w: str) -> Loss:
    tab = data.get("loss", {})
    _keys(tab, f"{w}loss", set(), {"max_tilt_deg", "ground_contact"})
    tilt = _num(tab.get("max_tilt_deg", Loss.max_tilt_deg), f"{w}loss.max_tilt_deg", True)
    if tilt >= 90.0:
        _fail(f"{w}loss.max_tilt_deg: expected less than 90 deg (the Euler singularity, "
              f"always a loss), got {tilt}")
    ground = tab.get("ground_contact", True)
    if not isinstance(ground, bool):
        _fail(f"{w}loss.ground_contact: expected true or false, got {ground!r}")
    return Loss(tilt, ground)


def _campaign_from_data(data: dict, path: Path, label: str, set_name: str = "") -> Campaign:
    """One campaign from its file's data (``label`` places a set's keys in messages).
    Over 80 lines: one check per table of the file, in the file's order, each with its own
    message."""
    src = str(path)
    _keys(data, src, {"campaign"}, set(TABLES))
    c = data["campaign"]
    # a set's keys are the set's (or, for chunk_size/output/description, [campaign]'s)
    w = f"{src}: {label.rstrip(': ')}" if label else f"{src}: campaign"
    _keys(c, w, {"name", "scenario", "controllers", "samples"},
          {"seed", "duration_s", "chunk_size", "output", "description"})
    name = c["name"]
    if not isinstance(name, str) or not name:
        _fail(f"{w}.name: expected a non-empty string, got {name!r}")
    if not isinstance(c["scenario"], str):
        _fail(f"{w}.scenario: expected a scenario name or a .toml path, got {c['scenario']!r}")
    scenario_path = _scenario_file(c["scenario"], path, f"{w}.scenario")
    try:
        sc = load_scenario(scenario_path)
    except ScenarioError as exc:
        raise CampaignError(f"{w}.scenario: {exc}") from None
    scenario_data = read_toml(scenario_path)  # the loaded file's data, for per-sample variants
    model = sc.model
    src = f"{src}: {label}".rstrip(": ") if label else src

    ctrls = _controllers(c["controllers"], model.name, w)
    samples = _int(c["samples"], f"{w}.samples", 1)
    seed = _int(c.get("seed", 0), f"{w}.seed", 0)
    chunk_size = _int(c.get("chunk_size", 16), f"{w}.chunk_size", 1)
    duration_s = None
    if "duration_s" in c:
        duration_s = _num(c["duration_s"], f"{w}.duration_s", positive=True)
        if duration_s > sc.duration_s:
            _fail(f"{w}.duration_s: {duration_s} s is longer than the scenario's "
                  f"{sc.duration_s} s")
    output = c.get("output", f"campaign_out/{name}")
    if not isinstance(output, str) or not output:
        _fail(f"{w}.output: expected a directory path, got {output!r}")

    param_names = [f.name for f in fields(model.params_type)]
    params_tab = data.get("params", {})
    if not isinstance(params_tab, dict):
        _fail(f"{src}: params: expected tables [params.<name>]")
    _keys(params_tab, f"{src}: params", set(), set(param_names))  # names a wrong unit
    params = {}
    for k, v in params_tab.items():
        if k not in param_names:
            _fail(f"{src}: params.{k}: {model.name} has no parameter {k!r}; expected one of "
                  f"{param_names}")
        params[k] = _dist(v, f"{src}: params.{k}")

    unc = None
    if "uncertainty_scale" in data:
        if not model.uncertainties:
            _fail(f"{src}: uncertainty_scale: {model.name} has no uncertainty set to scale")
        if scenario_data.get("plant", {}).get("uncertainty", "none") == "none":
            _fail(f"{src}: uncertainty_scale: scenario {sc.name} names no uncertainty set")
        unc = _dist(data["uncertainty_scale"], f"{src}: uncertainty_scale")

    dist_tab = data.get("disturbance", {})
    _keys(dist_tab, f"{src}: disturbance", set(), {"scale", "gusts"})
    scale = _dist(dist_tab["scale"], f"{src}: disturbance.scale") if "scale" in dist_tab else None
    gusts = None
    if "gusts" in dist_tab:
        g = dist_tab["gusts"]
        wg = f"{src}: disturbance.gusts"
        _keys(g, wg, {"rms", "corner_radps"}, {"n_modes"})
        rms = g["rms"] if isinstance(g["rms"], list) else [g["rms"]] * model.n_dist
        if len(rms) != model.n_dist:
            _fail(f"{wg}.rms: expected 1 or {model.n_dist} values ({list(model.dist_names)}), "
                  f"got {len(rms)}")
        gusts = Gusts(tuple(_num(r, f"{wg}.rms[{i}]") for i, r in enumerate(rms)),
                      _num(g["corner_radps"], f"{wg}.corner_radps", positive=True),
                      _int(g.get("n_modes", 16), f"{wg}.n_modes", 1))

    init_tab = data.get("initial_state", {})
    if not isinstance(init_tab, dict):
        _fail(f"{src}: initial_state: expected tables [initial_state.<state>]")
    _keys(init_tab, f"{src}: initial_state", set(), set(model.state_names))
    init = {}
    for k, v in init_tab.items():
        if k not in model.state_names:
            _fail(f"{src}: initial_state.{k}: {model.name} has no state {k!r}; expected one "
                  f"of {list(model.state_names)}")
        init[k] = _dist(v, f"{src}: initial_state.{k}")

    m = data.get("metrics", {})
    wm = f"{src}: metrics"
    _keys(m, wm, set(), {"transient_s", "settling_band"})
    band = m.get("settling_band", {})
    _keys(band, f"{wm}.settling_band", set(), set(sc.trajectory.channels))
    metrics = Metrics(_num(m.get("transient_s", 5.0), f"{wm}.transient_s"),
                      {k: _num(v, f"{wm}.settling_band.{k}", positive=True)
                       for k, v in band.items()})
    if not math.isfinite(metrics.transient_s) or metrics.transient_s < 0:
        _fail(f"{wm}.transient_s: expected a non-negative number")
    shape = _variations(data, "shape", sc.trajectory.bounds, scenario_data, f"{src}: ")
    reference = _variations(data, "reference", sc.trajectory.channels, scenario_data,
                            f"{src}: ")
    return Campaign(name=name, source=src, scenario_name=sc.name, scenario_data=scenario_data,
                    controllers=ctrls, samples=samples, seed=seed,
                    duration_s=duration_s, chunk_size=chunk_size, output=output,
                    params=params, uncertainty_scale=unc, disturbance_scale=scale, gusts=gusts,
                    initial_state=init, metrics=metrics, description=str(c.get("description", "")),
                    shape=shape, reference=reference, loss=_loss(data, f"{src}: "),
                    set_name=set_name)


def campaign_to_json(c: Campaign) -> str:
    """The campaign as JSON (saved beside its results, so reports and reruns need no file)."""
    def plain(v):
        if isinstance(v, (Dist, Gusts, Metrics, Variation, Loss)):
            return {f.name: plain(getattr(v, f.name)) for f in fields(v)}
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v
    return json.dumps({f.name: plain(getattr(c, f.name)) for f in fields(c)}, indent=1)


def campaign_from_json(text: str) -> Campaign:
    d = json.loads(text)
    dist = lambda x: None if x is None else Dist(x["kind"], tuple(x["args"]))  # noqa: E731
    d["controllers"] = tuple(d["controllers"])
    d["params"] = {k: dist(v) for k, v in d["params"].items()}
    d["initial_state"] = {k: dist(v) for k, v in d["initial_state"].items()}
    d["uncertainty_scale"] = dist(d["uncertainty_scale"])
    d["disturbance_scale"] = dist(d["disturbance_scale"])
    if d["gusts"] is not None:
        d["gusts"] = Gusts(tuple(d["gusts"]["rms"]), d["gusts"]["corner_radps"],
                           d["gusts"]["n_modes"])
    d["metrics"] = Metrics(**d["metrics"])
    for kind in ("shape", "reference"):
        d[kind] = {ch: {k: Variation(dist(v["dist"]), v["change"]) for k, v in keys.items()}
                   for ch, keys in d.get(kind, {}).items()}
    d["loss"] = Loss(**d.get("loss", {}))
    return Campaign(**d)
