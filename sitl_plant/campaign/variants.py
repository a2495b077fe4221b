"""Seeded variants of a scenario's bounds (the cave's shape) and references (OURS: neither
paper varies its scenario; this is the robustness campaign's generator, issue 15).

A campaign's ``[shape.<channel>]`` tables reshape the scenario's ``[constraints.<channel>]``,
its ``[reference.<channel>]`` tables the scenario's reference channel. Each key of such a table
is one draw per sample (a ``spec.Dist``) applied to every term of the channel (both walls, for
a bound) that has the parameter named by the key:

* any term parameter of ``autopilot.mavlink.signals`` (``height``, ``width_s``, ``center_s``,
  ``amplitude``, ``freq_radps``, ``phase_rad``, ``period_s``, ``value``, ``speed``...):
  ``change = "relative"`` (the default) makes it p (1 + draw), ``change = "add"`` p + draw (for
  instants and phases). An optional parameter a term leaves out (a sine's ``phase_rad``) starts
  from its default.
* ``gap`` (bounds only, relative): the corridor scaled about its midline, lo' = m + (1 + g)
  (lo - m) and hi' likewise, m the midpoint of the walls' constant parts (constant values and
  sine offsets): the cave's height (``pos_d_m``) or width (``pos_e_m``), bumps included. Applied
  after the term parameters.

Both walls of a channel move together (one draw per channel and key: the floor's and the
ceiling's bumps shift by the same time), so a corridor keeps its character. A reshaped corridor
that closes somewhere in the flight (hi - lo <= 0 at a control instant) is not flyable:
``check_flyable`` refuses it, and the campaign records that sample as an ERROR row.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from autopilot.mavlink.signals import term_parameters

CHANGES = ("relative", "add")
GAP = "gap"
# the parameters a term's value is linear in (scaling them scales the term)
_LINEAR = {"constant": ("value",), "sine": ("amplitude", "offset"), "gaussian": ("height",),
           "smooth_ramp": ("speed",), "filtered_square": ("amplitude",)}


@dataclass(frozen=True)
class Variation:
    """One key of a ``[shape.<ch>]`` or ``[reference.<ch>]`` table: its draw and how it
    changes the parameter. ``dist`` is a ``spec.Dist``."""

    dist: object
    change: str = "relative"


def _terms(spec) -> list[dict]:
    """A channel's terms as a list of tables (a bare number is one constant term)."""
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return [{"kind": "constant", "value": float(spec)}]
    return [dict(t) for t in spec]


def _has(terms: list[dict], key: str) -> bool:
    return any(key in term_parameters(t["kind"]) for t in terms)


def check_variation(kind: str, channel: str, key: str, change: str, scenario_data: dict,
                    where: str) -> None:
    """ValueError naming ``where`` unless ``key`` can change ``channel`` of the scenario
    (``kind``: "shape" for its constraints, "reference" for its reference)."""
    if change not in CHANGES:
        raise ValueError(f"{where}.change: {change!r} is not one of {list(CHANGES)}")
    if kind == "shape":
        box = scenario_data.get("constraints", {}).get(channel)
        if box is None:
            raise ValueError(f"{where}: the scenario has no constraints.{channel}")
        terms = _terms(box["lo"]) + _terms(box["hi"])
        if key == GAP:
            if change != "relative":
                raise ValueError(f"{where}: 'gap' is a relative change")
            return
    else:
        spec = scenario_data.get("reference", {}).get(channel)
        if spec is None:
            raise ValueError(f"{where}: the scenario has no reference.{channel}")
        terms = _terms(spec)
    if not _has(terms, key):
        params = sorted({p for t in terms for p in term_parameters(t["kind"])})
        raise ValueError(f"{where}: no term of the scenario's {channel} has a parameter "
                         f"{key!r}; its terms have {params}" + (" and 'gap'" if kind == "shape"
                                                                 else ""))


def _change_terms(terms: list[dict], key: str, draw: float, change: str) -> list[dict]:
    out = []
    for t in terms:
        params = term_parameters(t["kind"])
        if key in params:
            base = t.get(key, params[key])
            t = {**t, key: base * (1.0 + draw) if change == "relative" else base + draw}
        out.append(t)
    return out


def _constant_part(terms: list[dict]) -> float:
    return sum(t.get("value", 0.0) if t["kind"] == "constant" else
               t.get("offset", 0.0) if t["kind"] == "sine" else 0.0 for t in terms)


def _scaled_about(terms: list[dict], g: float, mid: float) -> list[dict]:
    """(1 + g) terms - g mid: every term scaled, plus one constant."""
    out = [{**t, **{k: t.get(k, term_parameters(t["kind"])[k]) * (1.0 + g)
                    for k in _LINEAR[t["kind"]]}} for t in terms]
    return out + [{"kind": "constant", "value": -g * mid}]


def apply_variations(data: dict, shape: dict, reference: dict, draws: dict[str, float]
                     ) -> dict:
    """A copy of scenario ``data`` with ``shape`` and ``reference`` (channel -> key ->
    Variation) applied; ``draws`` maps ``column(kind, channel, key)`` to the sample's draw."""
    data = copy.deepcopy(data)
    for ch, keys in shape.items():
        box = data["constraints"][ch]
        lo, hi = _terms(box["lo"]), _terms(box["hi"])
        for key, var in keys.items():
            if key != GAP:
                d = draws[column("shape", ch, key)]
                lo, hi = (_change_terms(lo, key, d, var.change),
                          _change_terms(hi, key, d, var.change))
        if GAP in keys:
            g = draws[column("shape", ch, GAP)]
            mid = 0.5 * (_constant_part(lo) + _constant_part(hi))
            lo, hi = _scaled_about(lo, g, mid), _scaled_about(hi, g, mid)
        data["constraints"][ch] = {"lo": lo, "hi": hi}
    for ch, keys in reference.items():
        terms = _terms(data["reference"][ch])
        for key, var in keys.items():
            terms = _change_terms(terms, key, draws[column("reference", ch, key)], var.change)
        data["reference"][ch] = terms
    return data


def column(kind: str, channel: str, key: str) -> str:
    """The results column of a draw: ``shape_<channel>_<key>`` or ``ref_<channel>_<key>``."""
    return f"{'shape' if kind == 'shape' else 'ref'}_{channel}_{key}"


def narrowest_gaps(trajectory, channels, duration_s: float, period_s: float
                   ) -> dict[str, tuple[float, float]]:
    """Per channel, the smallest hi - lo over the control instants of the flight and when."""
    out = {}
    ts = np.arange(0.0, duration_s + 0.5 * period_s, period_s)
    for ch in channels:
        lo, hi = trajectory.bounds[ch]
        gap = np.array([hi.eval(t)[0] - lo.eval(t)[0] for t in ts])
        k = int(np.argmin(gap))
        out[ch] = (float(gap[k]), float(ts[k]))
    return out


def check_flyable(trajectory, channels, duration_s: float, period_s: float, where: str
                  ) -> dict[str, float]:
    """The narrowest gap per reshaped channel; ValueError naming ``where`` if one closes."""
    gaps = narrowest_gaps(trajectory, channels, duration_s, period_s)
    for ch, (gap, t) in gaps.items():
        if gap <= 0.0:
            raise ValueError(f"{where}: the reshaped corridor {ch} closes (hi - lo = {gap:.3g} "
                             f"at t = {t:.2f} s): not flyable")
    return {ch: g for ch, (g, _) in gaps.items()}
