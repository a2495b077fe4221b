"""The controllers' main gains as parameters: typed views of their rows (``params_gains.py``),
the mixin that changes a running controller's gains live, and the follower the vehicle ticks.

* One view per controller family (``PpcNnGainParams``, ``BacksteppingGainParams``,
  ``SafeSodoGainParams``, ``PpcNn6DofGainParams``): ``param(...)`` fields, and ``changes()``,
  the gains-dataclass fields they set. The gains dataclasses take their defaults from ``changes()`` of the default view,
  so the papers' values are written once, in the table.
* ``Retunable`` (OURS): ``set_gains(gains)`` builds the new gains record (the compiled kernels
  read it per call, as an argument: no recompilation, the same compiled code) and writes it into
  the controller's record in place, keeping every state (filters, integrators, networks,
  observers). An observer whose estimate is ``xi + L x`` (the 2018 DOs, the 2023 SODOs)
  has its ``xi`` re-expressed at the last sample, ``xi += (L_old - L_new) x``, so that the
  estimate carries on from the same value instead of jumping by ``(L_new - L_old) x``
  (``_shift_observers`` of each controller). A change that would alter the record's layout
  (an array size) is refused: it needs a restart.
* ``LiveGains`` follows the parameters at each tick boundary: when the view changed, the
  controller's gains move to the new ones over CTL_GAIN_RAMP_T (a smooth ramp, see the class);
  a ``reboot_required`` field keeps its start value. Refused gains (the controller's own
  checks) leave the old ones and return the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.param_views import ParamReader, TypedView, param
from autopilot.params import TABLE

from ._compiled import pack_state

_REBOOT = {p.name for p in TABLE if p.reboot_required}


class GainView:
    """What a controller's gain view adds to ``TypedView`` (derive from both: ``(GainView,
    TypedView)``): ``changes()`` maps its fields to gains fields."""

    def changes(self) -> dict:
        raise NotImplementedError

    @classmethod
    def reboot_fields(cls) -> tuple[str, ...]:
        """The fields whose parameter applies at the next start only."""
        return tuple(f for f, (name, _) in cls.param_fields().items() if name in _REBOOT)


def _cascade_2018(v) -> dict:
    """The 2018 cascade's gains (spec sections 4.5, 6) from a view with the ``_CASCADE_2018``
    fields; K_A in (z, phi, theta, psi) order."""
    return dict(k_a_ps=(v.ka_z, v.ka_rp, v.ka_rp, v.ka_yaw), k_vr_ps=(v.kvr_v, v.kvr_r),
                k_pq_ps=(v.kpq, v.kpq), k_ab_ps=(v.kab, v.kab), cmd_filter_tau_s=v.tau_c)


@dataclass(frozen=True)
class BacksteppingGainParams(GainView, TypedView):
    """BS_*: the 2018 baseline's gains (``backstepping.BacksteppingGains``)."""

    ka_z: float = param("BS_KA_Z")
    ka_rp: float = param("BS_KA_RP")
    ka_yaw: float = param("BS_KA_YAW")
    kvr_v: float = param("BS_KVR_V")
    kvr_r: float = param("BS_KVR_R")
    kpq: float = param("BS_KPQ")
    kab: float = param("BS_KAB")
    tau_c: float = param("BS_TAU_C")

    def changes(self) -> dict:
        return _cascade_2018(self)


@dataclass(frozen=True)
class PpcNnGainParams(GainView, TypedView):
    """PPC_*: the 2018 controller's gains (``ppc_nn.PpcNnGains``, ``RbfNetworkGains``; also
    ``ppc_nn_sat``'s, whose gains derive from them)."""

    ka_z: float = param("PPC_KA_Z")
    ka_rp: float = param("PPC_KA_RP")
    ka_yaw: float = param("PPC_KA_YAW")
    kvr_v: float = param("PPC_KVR_V")
    kvr_r: float = param("PPC_KVR_R")
    kpq: float = param("PPC_KPQ")
    kab: float = param("PPC_KAB")
    tau_c: float = param("PPC_TAU_C")
    do_vr: float = param("PPC_DO_VR")
    do_pq: float = param("PPC_DO_PQ")
    do_ab: float = param("PPC_DO_AB")
    nn_vr: float = param("PPC_NN_G_VR")
    nn_pq: float = param("PPC_NN_G_PQ")
    nn_ab: float = param("PPC_NN_G_AB")
    rho0_z: float = param("PPC_RHO0_Z")
    rho0_att: float = param("PPC_RHO0_ATT")
    rho_inf_z: float = param("PPC_RHOINF_Z")
    rho_inf_att: float = param("PPC_RHOINF_ATT")
    rho_decay: float = param("PPC_RHO_DECAY")

    def changes(self) -> dict:
        return dict(_cascade_2018(self), **self.network_changes(),
                    do_gain_vr_ps=self.do_vr, do_gain_pq_ps=self.do_pq, do_gain_ab_ps=self.do_ab,
                    nn_gain_vr=self.nn_vr, rho0_z_m=self.rho0_z,
                    rho0_att_rad=(self.rho0_att,) * 3, rho_inf_z_m=self.rho_inf_z,
                    rho_inf_att_rad=(self.rho_inf_att,) * 3, ppf_decay_per_s=self.rho_decay)

    def network_changes(self) -> dict:
        """The fields of ``ppc_nn.RbfNetworkGains`` among them."""
        return dict(nn_gain_pq=self.nn_pq, nn_gain_ab=self.nn_ab)


@dataclass(frozen=True)
class SafeSodoGainParams(GainView, TypedView):
    """SSODO_*: the 2023 controller's gains (``safe_sodo.SafeSodoGains``, every variant and
    ``safe_sodo_sat``); each SODO from its double pole w: kappa_1 = 2 w, kappa_2 = w^2."""

    k1_xy: float = param("SSODO_K1_XY")
    k1_z: float = param("SSODO_K1_Z")
    k2_xy: float = param("SSODO_K2_XY")
    k2_z: float = param("SSODO_K2_Z")
    k3: float = param("SSODO_K3")
    k4_rp: float = param("SSODO_K4_RP")
    k4_yaw: float = param("SSODO_K4_YAW")
    k5: float = param("SSODO_K5")
    klam1: float = param("SSODO_KLAM1")
    klam2: float = param("SSODO_KLAM2")
    klam3: float = param("SSODO_KLAM3")
    klam4: float = param("SSODO_KLAM4")
    klam5: float = param("SSODO_KLAM5")
    do1_w: float = param("SSODO_DO1_W")
    do2_w: float = param("SSODO_DO2_W")
    do3_w: float = param("SSODO_DO3_W")

    def changes(self) -> dict:
        return dict(k1_ps=(self.k1_xy, self.k1_xy, self.k1_z),
                    k2_ps=(self.k2_xy, self.k2_xy, self.k2_z), k3_ps=(self.k3,) * 3,
                    k4_ps=(self.k4_rp, self.k4_rp, self.k4_yaw), k5_ps=(self.k5, self.k5),
                    k_lambda1_ps=self.klam1, k_lambda2_ps=self.klam2, k_lambda3_ps=self.klam3,
                    k_lambda4_ps=self.klam4, k_lambda5_ps=self.klam5,
                    kappa11_ps=2.0 * self.do1_w, kappa12_ps2=self.do1_w ** 2,
                    kappa21_ps=2.0 * self.do2_w, kappa22_ps2=self.do2_w ** 2,
                    kappa31_ps=2.0 * self.do3_w, kappa32_ps2=self.do3_w ** 2)


@dataclass(frozen=True)
class PpcNn6DofGainParams(GainView, TypedView):
    """PPC6_*: the 6-DOF 2018 ideas' gains (``ppc_nn_6dof.PpcNn6DofGains``)."""

    k1_xy: float = param("PPC6_K1_XY")
    k1_z: float = param("PPC6_K1_Z")
    k2_xy: float = param("PPC6_K2_XY")
    k2_z: float = param("PPC6_K2_Z")
    klam1: float = param("PPC6_KLAM1")
    klam2: float = param("PPC6_KLAM2")
    klam3: float = param("PPC6_KLAM3")
    klam4: float = param("PPC6_KLAM4")
    klam5: float = param("PPC6_KLAM5")
    ka: float = param("PPC6_KA")
    kw_rp: float = param("PPC6_KW_RP")
    kw_yaw: float = param("PPC6_KW_YAW")
    kab: float = param("PPC6_KAB")
    do_vel: float = param("PPC6_DO_VEL")
    do_omega: float = param("PPC6_DO_OMG")
    do_flap: float = param("PPC6_DO_FLAP")
    rho0: float = param("PPC6_RHO0")
    rho_inf: float = param("PPC6_RHOINF")
    rho_decay: float = param("PPC6_RHO_DECAY")

    def changes(self) -> dict:
        return dict(k1_ps=(self.k1_xy, self.k1_xy, self.k1_z),
                    k2_ps=(self.k2_xy, self.k2_xy, self.k2_z), k_lambda1_ps=self.klam1,
                    k_lambda2_ps=self.klam2, k_lambda3_ps=self.klam3, k_lambda4_ps=self.klam4,
                    k_lambda5_ps=self.klam5, k_a_ps=(self.ka,) * 3,
                    k_omega_ps=(self.kw_rp, self.kw_rp, self.kw_yaw), k_ab_ps=(self.kab,) * 2,
                    do_gain_vel_ps=self.do_vel, do_gain_omega_ps=self.do_omega,
                    do_gain_flap_ps=self.do_flap, rho0_rad=(self.rho0,) * 3,
                    rho_inf_rad=(self.rho_inf,) * 3, ppf_decay_per_s=self.rho_decay)


class Retunable:
    """Live gains for a compiled controller (see the module docstring). Mixed in before the
    controller's wrapper class; the concrete class sets ``gain_view`` and, if it has observers
    of the ``xi + L x`` form, ``_shift_observers``."""

    gain_view: type[GainView] | None = None

    def reset(self, t_s, x) -> None:
        super().reset(t_s, x)
        self._x_reset = pack_state(x)  # what the observers started from (for set_gains)

    def set_gains(self, gains) -> None:
        """Use ``gains`` from the next update on, every state kept; ValueError (nothing
        changed) if the controller refuses them or they change the record's layout."""
        fresh = type(self)(gains)  # the controller's own checks, and the new record
        old_aux, new_aux = getattr(self, "_aux", None), getattr(fresh, "_aux", None)
        if fresh._record.dtype != self._record.dtype or not (
                old_aux is None or np.array_equal(old_aux, new_aux)):
            raise ValueError(f"{self._who}: these gains change the controller's layout; "
                             f"they apply at the next start")
        z = getattr(self, "_z", None)
        if z is not None:
            x_reset = (self._x_reset.reshape(z.shape[:-1] + self._x_reset.shape[-1:])
                       if self._first else None)
            self._shift_observers(z, x_reset, self.gains, gains)
        self._record[...] = fresh._record  # in place: a compiled loop's LoopSpec holds it
        self.gains = gains

    def _shift_observers(self, z: np.ndarray, x_reset: np.ndarray | None, old, new) -> None:
        """Re-express the observers' states in ``z`` (rows) for the gains ``new`` so that their
        estimates at the last sample are unchanged; ``x_reset`` (packed measured state at
        reset, rows) when no update has run since, else None (the last sample is in ``z``).
        Default: no state depends on the gains."""


def shift_estimate(z, o_xi, x, gain_old, gain_new) -> None:
    """``xi += (L_old - L_new) x`` on ``z[..., o_xi:o_xi + n]`` (``x (..., n)``): the estimate
    ``xi + L x`` keeps its value at ``x`` under the new gain ``L``."""
    n = x.shape[-1]
    z[..., o_xi:o_xi + n] += (gain_old - gain_new) * x


class LiveGains:
    """The controller's gains followed from the parameters (see the module docstring).

    A change is applied as a ramp (bumpless transfer, OURS; K. J. Astrom and T. Hagglund,
    "Advanced PID Control", ISA 2006, section 13.5 on bumpless parameter changes): over
    ``CTL_GAIN_RAMP_T`` seconds (its value when the ramp starts) of controller time each tick
    gets the view's values moved along a quintic smoothstep from the gains in use to the new
    ones, the last tick exactly the new ones. Why:
    in a dynamic-surface or command-filtered cascade a step of a gain is a step of a virtual
    control, which the next filter differentiates into a spike down the chain (measured on
    the cave, safe_sodo_nospa at 10 s: a step of SSODO_KLAM1 5 -> 15 diverged, the ramp flies
    it). ``controller`` without a ``gain_view`` (the hover controllers) is left as it is.
    """

    def __init__(self, controller, params: ParamReader):
        self.controller = controller
        self.view_type = getattr(controller, "gain_view", None)
        self._seen = self._applied = self._start = self._from = self._target = None
        self._t0_s: float | None = None
        self._ramp_s = 0.0
        if self.view_type is not None:
            self._start = params.view(self.view_type)
            problem = self.refresh(params, 0.0)
            if problem:
                raise ValueError(problem)

    def refresh(self, params: ParamReader, t_s: float) -> str | None:
        """At controller time ``t_s``, the ramp's next gains if the parameters moved; the
        reason if the controller refused them (the gains in use stay), else None."""
        if self.view_type is None:
            return None
        view = params.view(self.view_type)
        if view is not self._seen and view != self._seen:  # (a plain mapping: a new equal view)
            self._seen = view
            target = replace(view, **{f: getattr(self._start, f)
                                      for f in self.view_type.reboot_fields()})
            if target != self._target:
                # the ramp's time is the one set when it starts: a CTL_GAIN_RAMP_T set during
                # a ramp would otherwise move the blend, a step of the gains
                self._from, self._target, self._t0_s = self._applied, target, t_s
                self._ramp_s = params["CTL_GAIN_RAMP_T"]
        if self._applied == self._target:
            return None
        if t_s < self._t0_s:  # the controller's time went back (a restart): the ramp too
            self._from, self._t0_s = self._applied, t_s
        ramp_s = self._ramp_s
        w = 1.0 if self._from is None or ramp_s <= 0.0 else (t_s - self._t0_s) / ramp_s
        live = self._target if w >= 1.0 else _blend(self._from, self._target, _smooth(w))
        ctrl = self.controller
        try:
            ctrl.set_gains(replace(ctrl.gains, **live.changes()))
        except ValueError as exc:
            self._target = self._applied  # given up: the gains in use stay
            return f"controller gains unchanged: {exc}"
        self._applied = live
        return None


def _smooth(w: float) -> float:
    """The quintic smoothstep 6 w^5 - 15 w^4 + 10 w^3 of w clipped to [0, 1]: 0 to 1 with zero
    first and second derivatives at both ends."""
    w = min(max(w, 0.0), 1.0)
    return w * w * w * (w * (6.0 * w - 15.0) + 10.0)


def _blend(a: GainView, b: GainView, w: float) -> GainView:
    """The view ``a + w (b - a)``, field by field."""
    return replace(a, **{f: getattr(a, f) + w * (getattr(b, f) - getattr(a, f))
                         for f in type(a).param_fields()})
