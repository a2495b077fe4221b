"""What a scenario flight records of the vehicle, from its MAVLink messages only, and the
per-channel report ``heli-gcs fly-scenario`` prints. Pure: messages in, arrays and numbers out.

A ``Recorder`` keeps, per control instant (``time_usec``, or ``time_boot_ms`` for the standard
messages, which carry whole milliseconds: an instant is the control instant at or after it,
exact for control periods of at least 1 ms), the fields of

* LOCAL_POSITION_NED: ``pos_ned_m``, ``vel_ned_mps``;
* ATTITUDE: ``euler_rad`` (roll, pitch, yaw), ``omega_frd_radps`` (body rates p, q, r);
* HELI_ROTOR_STATE: ``flap_rad`` (a, b), ``actuator`` (the applied inputs, model order/units);
* HELI_PPF_STATE (the 2018 controllers): ``ppf_err_z_m``, ``ppf_err_euler_rad`` (tracking
  errors, z up), ``ppf_rho_z_m``, ``ppf_rho_euler_rad`` (prescribed bounds; NaN for the
  baseline), ``flap_d_rad`` (desired flapping), ``blf_margin_rad``;
* HELI_SAFETY_STATE (any controller flying with bounds): per HELI_CONSTRAINED_STATE channel
  ``<ch>`` (``pos_n_m`` ... ``flap_b_rad``, names with units): ``lower_<ch>``, ``upper_<ch>``,
  ``margin_<ch>`` (the vehicle's distance to the nearer bound), ``safe_<ch>`` (the SPA's safe
  reference, NaN without one), ``spa_case_<ch>``;
* HELI_DIST_ESTIMATE: ``dhat_translation`` (loop 1: NED m/s^2 for the 2023 paper's d1; the
  2018 paper's [v (m/s^2), -, r (rad/s^2)]), ``dhat_rotation_radps2`` (loop 2),
  ``dhat_flapping_radps`` (loop 3), each (3,), NaN where unused;

and the reference the ground station sent for each instant (``ref_pos_ned_m``,
``ref_vel_ned_mps``, ``ref_acc_ned_mps2``, ``ref_euler_rad``, ``ref_euler_rate_radps``,
``ref_euler_acc_radps2``; as the vehicle flew it). ``arrays(t_us)`` aligns every
series on a grid of instants (NaN where nothing came); ``save``/``load_recording`` write and
read them as one ``.npz`` (keys as above, plus ``t_us``, ``period_us`` and ``meta``, a JSON
string: scenario, counts of missing instants per message), the file ``python -m
sitl_plant.figures --via-sitl`` computes the papers' claim figures from.

``report(arrays, ...)`` is what the vehicle itself says, per channel with its unit: tracking
error max/rms of each referenced channel, the smallest constraint margin with its time and
the time spent outside the bounds, the largest error/bound ratio of each prescribed-
performance channel, and the flapping peaks.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.mavlink.signals import BOUND_CHANNELS, REF_CHANNELS

CONSTRAINED = BOUND_CHANNELS
"""HELI_CONSTRAINED_STATE channels in array order (the dialect's enum): pos_n_m ... flap_b_rad."""
PPF_CHANNELS = ("z", "phi", "theta", "psi")
REF_SERIES = ("ref_pos_ned_m", "ref_vel_ned_mps", "ref_acc_ned_mps2", "ref_euler_rad",
              "ref_euler_rate_radps", "ref_euler_acc_radps2")
_DIST = {1: "dhat_translation", 2: "dhat_rotation_radps2", 3: "dhat_flapping_radps"}
RECORDED_MESSAGES = ("LOCAL_POSITION_NED", "ATTITUDE", "HELI_ROTOR_STATE", "HELI_PPF_STATE",
                     "HELI_SAFETY_STATE", "HELI_DIST_ESTIMATE")
"""What a scenario experiment streams at the control rate (SET_MESSAGE_INTERVAL) and records."""


def unit(channel: str) -> str:
    """The unit a channel name ends with (``pos_e_m`` -> ``m``, ``phi_rad`` -> ``rad``)."""
    return channel.rsplit("_", 1)[-1]


class Recorder:
    """Per-instant series of the vehicle's messages (see the module docstring); ``period_us``
    is the control period (at least 1 ms: the standard messages' ms time stamps)."""

    def __init__(self, period_us: int):
        if period_us < 1000:
            raise ValueError(f"control period {period_us} us: time_boot_ms stamps need >= 1 ms")
        self.period_us = int(period_us)
        self.raw: dict[str, dict[int, tuple]] = {}  # kind -> instant -> the kept fields
        self.latest_t_us = -1  # the newest instant any recorded message was for

    def instant_us(self, msg) -> int:
        """The control instant a message is for [us]."""
        t = getattr(msg, "time_usec", None)
        if t is not None:
            return int(t)
        ms = int(msg.time_boot_ms) * 1000  # truncated to the ms: the instant at or after it
        p = self.period_us
        return -(-ms // p) * p

    def add(self, msg) -> int | None:
        """Record ``msg`` if it is one of RECORDED_MESSAGES; its instant [us], else None.
        Kept as the message's raw fields (split into series by ``arrays``): at the control
        rate this runs for every message."""
        kind = msg.get_type()
        fields = _RAW.get(kind)
        if fields is None:
            return None
        t = self.instant_us(msg)
        if kind == "HELI_DIST_ESTIMATE":
            kind = f"{kind}_{int(msg.loop)}"
        raw = self.raw.get(kind)
        if raw is None:
            raw = self.raw[kind] = {}
        raw[t] = tuple(getattr(msg, f) for f in fields)
        if t > self.latest_t_us:
            self.latest_t_us = t
        return t

    def add_reference(self, t_us: int, sample: dict[str, tuple]) -> None:
        """The reference sent for instant ``t_us`` (``REF_SERIES`` keys; HELI_REFERENCE
        carries doubles: as the vehicle flew it)."""
        self.raw.setdefault("reference", {})[int(t_us)] = tuple(
            tuple(float(v) for v in sample[name]) for name in REF_SERIES)

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded, per type (HELI_DIST_ESTIMATE per loop)."""
        return {k: len(v) for k, v in self.raw.items()}

    def instants_us(self, kind: str = "ATTITUDE") -> np.ndarray:
        """The instants recorded of a message type, sorted."""
        return np.array(sorted(self.raw.get(kind, {})), dtype=np.int64)

    def arrays(self, t_us: np.ndarray) -> dict[str, np.ndarray]:
        """Every series on the instants ``t_us`` (K,): (K,) or (K, n), NaN where missing."""
        t_us = np.asarray(t_us, dtype=np.int64)
        out: dict[str, np.ndarray] = {"t_us": t_us}
        times = t_us.tolist()
        for kind, values in self.raw.items():
            rows = [values.get(t) for t in times]
            base = "HELI_DIST_ESTIMATE" if kind.startswith("HELI_DIST_ESTIMATE") else kind
            out.update(_SERIES[base](rows, kind))
        return out

    def missing(self, t_us: np.ndarray) -> dict[str, int]:
        """Per recorded message type, how many of the instants ``t_us`` it lacks."""
        want = set(np.asarray(t_us).tolist())
        return {kind: len(want - set(values)) for kind, values in self.raw.items()}


_RAW = {  # message -> the fields kept
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "HELI_ROTOR_STATE": ("flap_a", "flap_b", "actuator"),
    "HELI_PPF_STATE": ("error", "bound", "flap_d", "blf_margin"),
    "HELI_SAFETY_STATE": ("lower", "upper", "margin", "safe_ref", "spa_case"),
    "HELI_DIST_ESTIMATE": ("estimate",),
}


def _col(rows: list, j: int, n: int = 0) -> np.ndarray:
    """Field ``j`` of every row: (K,) for a scalar field, (K, n) for an array one; NaN rows
    where nothing came."""
    out = np.full((len(rows), n) if n else len(rows), np.nan)
    for k, r in enumerate(rows):
        if r is not None:
            out[k] = r[j]
    return out


def _cols(rows: list, js) -> np.ndarray:
    """Scalar fields ``js`` of every row side by side: (K, len(js))."""
    return np.stack([_col(rows, j) for j in js], axis=-1)


def _safety(rows, _kind):
    out = {}
    for j, prefix in enumerate(("lower", "upper", "margin", "safe", "spa_case")):
        a = _col(rows, j, len(CONSTRAINED))
        for i, ch in enumerate(CONSTRAINED):
            out[f"{prefix}_{ch}"] = a[:, i]
    return out


def _ppf(rows, _kind):
    err, rho = _col(rows, 0, 4), _col(rows, 1, 4)
    return {"ppf_err_z_m": err[:, 0], "ppf_err_euler_rad": err[:, 1:],
            "ppf_rho_z_m": rho[:, 0], "ppf_rho_euler_rad": rho[:, 1:],
            "flap_d_rad": _col(rows, 2, 2), "blf_margin_rad": _col(rows, 3, 2)}


def _dist(rows, kind):
    name = _DIST.get(int(kind.rsplit("_", 1)[1]))
    return {} if name is None else {name: _col(rows, 0, 3)}


_SERIES = {  # raw kind -> the named series of its rows (the module docstring's names)
    "LOCAL_POSITION_NED": lambda rows, _k: {"pos_ned_m": _cols(rows, (0, 1, 2)),
                                            "vel_ned_mps": _cols(rows, (3, 4, 5))},
    "ATTITUDE": lambda rows, _k: {"euler_rad": _cols(rows, (0, 1, 2)),
                                  "omega_frd_radps": _cols(rows, (3, 4, 5))},
    "HELI_ROTOR_STATE": lambda rows, _k: {"flap_rad": _cols(rows, (0, 1)),
                                          "actuator": _col(rows, 2, 4)},
    "HELI_PPF_STATE": _ppf,
    "HELI_SAFETY_STATE": _safety,
    "HELI_DIST_ESTIMATE": _dist,
    "reference": lambda rows, _k: {name: _col(rows, j, 3) for j, name in enumerate(REF_SERIES)},
}


def save_recording(path: str | Path, arrays: dict[str, np.ndarray], period_us: int,
                   meta: dict) -> Path:
    """Write ``arrays`` (``Recorder.arrays``) with the period and ``meta`` to ``path``
    (.npz), through a temporary file renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    with open(part, "wb") as f:
        np.savez_compressed(f, period_us=np.int64(period_us), meta=np.array(json.dumps(meta)),
                            **arrays)
    part.replace(path)
    return path


def load_recording(path: str | Path) -> tuple[dict[str, np.ndarray], int, dict]:
    """A saved recording: its arrays, control period [us] and metadata."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k not in ("period_us", "meta")}
        return arrays, int(z["period_us"]), json.loads(str(z["meta"]))


# ---- the report: what the vehicle says, per channel with units


@dataclass(frozen=True)
class ChannelStat:
    name: str
    unit: str
    value: float  # the max (tracking, ratio, peak) or the min (margin)
    rms: float = math.nan  # tracking only
    at_s: float = math.nan  # margins: when the minimum was
    violated_s: float = 0.0  # margins: time outside the bounds

    def as_dict(self) -> dict:
        return {k: v for k, v in vars(self).items() if not (isinstance(v, float)
                                                             and math.isnan(v))}


@dataclass(frozen=True)
class FlightReport:
    tracking: list[ChannelStat]  # |vehicle - reference|, per referenced channel
    margins: list[ChannelStat]  # the vehicle's distance to the nearer bound
    ppf_ratios: list[ChannelStat]  # |error| / prescribed bound, per channel
    flapping_peaks: list[ChannelStat]  # max |a|, |b|

    def as_dict(self) -> dict:
        return {k: [s.as_dict() for s in getattr(self, k)]
                for k in ("tracking", "margins", "ppf_ratios", "flapping_peaks")}

    def lines(self) -> list[str]:
        out = []
        for s in self.tracking:
            out.append(f"  tracking error {s.name:10s} max {s.value:.4f} {s.unit}, rms "
                       f"{s.rms:.4f} {s.unit}")
        for s in self.margins:
            state = (f"VIOLATED for {s.violated_s:.3f} s" if s.violated_s > 0 else "held")
            out.append(f"  margin {s.name:10s} min {s.value:+.4f} {s.unit} at t = "
                       f"{s.at_s:.3f} s: {state}")
        if self.ppf_ratios:
            out.append("  error/bound ratio max " + ", ".join(
                f"{s.name} {s.value:.4f}" for s in self.ppf_ratios))
        if self.flapping_peaks:
            out.append("  flapping peak " + ", ".join(
                f"|{s.name}| {s.value:.4f} {s.unit}" for s in self.flapping_peaks))
        return out


def _finite(a: np.ndarray) -> bool:
    return bool(np.isfinite(a).any())


def report(arrays: dict[str, np.ndarray], channels, period_us: int) -> FlightReport:
    """The per-channel report of recorded ``arrays`` (``Recorder.arrays``) for the referenced
    ``channels`` (names of REF_CHANNELS); a statistic is over the instants that have it."""
    t_s = arrays["t_us"] * 1e-6
    tracking = []
    ref_of = {"pos_n_m": ("ref_pos_ned_m", "pos_ned_m", 0), "pos_e_m": ("ref_pos_ned_m",
              "pos_ned_m", 1), "pos_d_m": ("ref_pos_ned_m", "pos_ned_m", 2),
              "phi_rad": ("ref_euler_rad", "euler_rad", 0),
              "theta_rad": ("ref_euler_rad", "euler_rad", 1),
              "psi_rad": ("ref_euler_rad", "euler_rad", 2)}
    for ch in REF_CHANNELS:
        r_name, v_name, i = ref_of[ch]
        if ch not in channels or r_name not in arrays or v_name not in arrays:
            continue
        e = arrays[v_name][:, i] - arrays[r_name][:, i]
        if ch == "psi_rad":
            e = (e + math.pi) % (2 * math.pi) - math.pi
        e = np.abs(e[np.isfinite(e)])
        if len(e):
            tracking.append(ChannelStat(ch, unit(ch), float(e.max()),
                                        rms=float(np.sqrt(np.mean(e * e)))))
    margins = []
    for ch in CONSTRAINED:
        m = arrays.get(f"margin_{ch}")
        lo = arrays.get(f"lower_{ch}")
        if m is None or lo is None or not _finite(lo) or np.all(np.abs(lo[np.isfinite(lo)])
                                                                 >= 1e3):
            continue  # unconstrained (the cave's X: +-1e4 m) or never reported
        ok = np.isfinite(m)
        k = int(np.argmin(np.where(ok, m, np.inf)))
        margins.append(ChannelStat(ch, unit(ch), float(m[k]), at_s=float(t_s[k]),
                                   violated_s=float(np.sum(m[ok] < 0) * period_us * 1e-6)))
    ratios = []
    for key, i, e_name, r_name in (("z", None, "ppf_err_z_m", "ppf_rho_z_m"),
                                   ("phi", 0, "ppf_err_euler_rad", "ppf_rho_euler_rad"),
                                   ("theta", 1, "ppf_err_euler_rad", "ppf_rho_euler_rad"),
                                   ("psi", 2, "ppf_err_euler_rad", "ppf_rho_euler_rad")):
        if e_name not in arrays or r_name not in arrays:
            continue
        e, rho = arrays[e_name], arrays[r_name]
        if i is not None:
            e, rho = e[:, i], rho[:, i]
        q = np.abs(e) / rho
        if _finite(q):
            ratios.append(ChannelStat(key, "1", float(np.nanmax(q))))
    peaks = []
    if "flap_rad" in arrays and _finite(arrays["flap_rad"]):
        for i, s in enumerate("ab"):
            peaks.append(ChannelStat(s, "rad", float(np.nanmax(np.abs(arrays["flap_rad"][:, i])))))
    return FlightReport(tracking, margins, ratios, peaks)
