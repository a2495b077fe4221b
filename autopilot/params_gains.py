"""The controllers' main gains as rows of the parameter table (``params.TABLE`` ends with
``GAIN_TABLE``) and the papers' stability conditions between them (``GAIN_RULES``).

One prefix per controller family, PX4-style (MC_ROLL_P, MPC_XY_P):

* ``PPC_``: the 2018 paper's prescribed-performance controller (``ppc_nn`` and its variant
  ``ppc_nn_sat``, flapping_attitude model); ``BS_``: its plain backstepping baseline
  (``backstepping``), whose gains the spec takes equal to the proposed design's (spec
  ``paper-cja2018-flapping-ppc.md`` section 6): the two share one list of rows below
  (``_CASCADE_2018``), so the values are written once.
* ``SSODO_``: the 2023 paper's SODO-based safe tracking controller (``safe_sodo``, its Fig. 14
  variants and ``safe_sodo_sat``; spec ``paper-ma2023-spa-sodo.md`` section 9).
* ``PPC6_``: the 2018 ideas on the 6-DOF helicopter (``ppc_nn`` of ``six_dof``, OURS): its
  outer loop's gains are the 2023 reconstruction's (the ``SSODO_`` list's K1, K2 and
  K_lambda rows, under this prefix: one list, ``_OUTER_2023``), its inner loop's its own.

Defaults are the papers' (reconstructed) values exactly: the gains dataclasses of the controllers
take their defaults from these rows (``control/gain_params.py``), so the value lives here only.
Vector gains are split as PX4 splits them: horizontal / vertical (``_XY``, ``_Z``), roll-pitch /
yaw (``_RP``, ``_YAW``); a channel pair the papers always set equal is one row. Each SODO is
set by its double pole (``SSODO_DO1_W`` = w: kappa_1 = 2 w, kappa_2 = w^2, the spec's "double
poles at -6, -10, -20"), so any accepted value keeps the observer Hurwitz and critically damped.

Ranges (OURS): about a factor 5-10 below and 4-5 above the paper's value, and never beyond
200 1/s for any rate-like gain: at the lowest control rate (CTL_RATE_HZ 200, dt 5 ms) a loop
gain k with k dt > 1 is no longer a continuous-time design sampled fast enough. Below the range
the cascade's time-scale separation (spec ma2023 section 9: about 3x per loop) inverts against
the next loop. Observer and network gains may be 0 (switches them off, as the ablations do).

What applies live and what at the next start: every gain here changes from the next control
tick on, as a ramp over CTL_GAIN_RAMP_T (bumpless transfer, ``gain_params.LiveGains``), without
resetting the controller's states; an observer's state is re-expressed so that its estimate
does not jump (``gain_params.Retunable``). The 2018 funnel (PPC_RHO*) is
``reboot_required``: the prescribed-performance guarantee is a bound rho(t) fixed from the
reset instant (Bechlioulis and Rovithakis, "Robust adaptive control of feedback linearizable
MIMO nonlinear systems with prescribed performance", IEEE TAC 53(9), 2008); moving it in flight
could put the error outside the funnel at once, where the error transformation is undefined.

Stable indices are given in order from ``FIRST_INDEX``; append only (a retired row goes to
``params.RETIRED``).
"""

from __future__ import annotations

from autopilot.param_rows import Get, P, Rule

FIRST_INDEX = 22  # the next free stable index after params.TABLE's own rows

# (suffix, default, lo, hi, unit, description): the 2018 cascade (spec
# sections 4.5 and 6); K_A's channel order is (z, phi, theta, psi)
_CASCADE_2018 = (
    ("KA_Z", 2.0, 0.2, 10.0, "1/s", "Loop 1 gain K_A on the height error (Eq. 22)"),
    ("KA_RP", 3.0, 0.3, 15.0, "1/s", "Loop 1 gain K_A on the roll and pitch errors (Eq. 22)"),
    ("KA_YAW", 2.0, 0.2, 10.0, "1/s", "Loop 1 gain K_A on the yaw error (Eq. 22)"),
    ("KVR_V", 3.0, 0.3, 20.0, "1/s", "Loop 2a gain K_Vr on the vertical velocity error "
     "(Eq. 31)"),
    ("KVR_R", 5.0, 0.5, 25.0, "1/s", "Loop 2a gain K_Vr on the yaw rate error (Eq. 31)"),
    ("KPQ", 10.0, 1.0, 50.0, "1/s", "Loop 2b gain K_pq on the roll and pitch rate errors "
     "(Eq. 32)"),
    ("KAB", 20.0, 2.0, 100.0, "1/s", "Loop 3 gains k_a, k_b on the flapping errors (Eq. 43)"),
    ("TAU_C", 0.01, 0.002, 0.05, "s", "Command filter time constant tau_c of dx2d/dt, dx3d/dt "
     "(RECONSTRUCTED); 1/tau_c must exceed every loop gain"),
)
_PPC_ONLY = (
    ("DO_VR", 10.0, 0.0, 100.0, "1/s", "Disturbance observer gain Lambda_Vr (Eq. 35); 0 = off"),
    ("DO_PQ", 10.0, 0.0, 100.0, "1/s", "Disturbance observer gain Lambda_pq (Eq. 36); 0 = off"),
    ("DO_AB", 20.0, 0.0, 200.0, "1/s", "Disturbance observer gain Lambda_ab (Eq. 45); 0 = off"),
    ("NN_G_VR", 2.0, 0.0, 20.0, "", "RBF network adaptation gain Gamma_Vr (Eq. 33); 0 = off"),
    ("NN_G_PQ", 2.0, 0.0, 20.0, "", "RBF network adaptation gain Gamma_pq (Eq. 34); 0 = off"),
    ("NN_G_AB", 0.5, 0.0, 5.0, "", "RBF network adaptation gain Gamma_ab (Eq. 44); 0 = off"),
)
_FUNNEL_2018 = (  # FOUND values; reboot required (the module docstring)
    ("RHO0_Z", 15.0, 0.5, 50.0, "m", "Prescribed performance rho_0 of the height error"),
    ("RHO0_ATT", 15.0, 0.5, 50.0, "rad", "Prescribed performance rho_0 of the attitude errors"),
    ("RHOINF_Z", 1.0, 0.05, 10.0, "m", "Prescribed performance rho_inf of the height error"),
    ("RHOINF_ATT", 1.0, 0.02, 10.0, "rad", "Prescribed performance rho_inf of the attitude "
     "errors"),
    ("RHO_DECAY", 1.0, 0.05, 5.0, "1/s", "Prescribed performance decay rate l"),
)
# the 2023 cascade (spec ma2023 sections 6-9): position, velocity, attitude, body rate, flapping
_SAFE_SODO = (
    ("K1_XY", 1.0, 0.2, 3.0, "1/s", "Position gain K1, north and east (paper (22) loop)"),
    ("K1_Z", 1.2, 0.2, 3.0, "1/s", "Position gain K1, down"),
    ("K2_XY", 2.0, 0.4, 10.0, "1/s", "Velocity gain K2, north and east (paper (27) loop)"),
    ("K2_Z", 2.5, 0.4, 10.0, "1/s", "Velocity gain K2, down"),
    ("K3", 3.0, 0.5, 15.0, "1/s", "Attitude gain K3, roll, pitch and yaw (paper (42) loop)"),
    ("K4_RP", 10.0, 2.0, 50.0, "1/s", "Body rate gain K4, roll and pitch rates (paper (47) loop)"),
    ("K4_YAW", 8.0, 1.5, 50.0, "1/s", "Body rate gain K4, yaw rate"),
    ("K5", 40.0, 8.0, 180.0, "1/s", "Flapping gain K5 (paper (61) loop)"),
    ("KLAM1", 5.0, 1.0, 20.0, "1/s", "DSC filter gain K_lambda1 of the safe position (22)"),
    ("KLAM2", 15.0, 3.0, 60.0, "1/s", "DSC filter gain K_lambda2 of the desired velocity (27)"),
    ("KLAM3", 20.0, 4.0, 80.0, "1/s", "DSC filter gain K_lambda3 of the safe attitude (42)"),
    ("KLAM4", 60.0, 12.0, 200.0, "1/s", "DSC filter gain K_lambda4 of the desired body rate (47)"),
    ("KLAM5", 120.0, 24.0, 200.0, "1/s", "DSC filter gain K_lambda5 of the safe flapping (61)"),
    ("DO1_W", 6.0, 1.0, 30.0, "rad/s", "SODO-1 (velocity) double pole w: kappa11 = 2 w, "
     "kappa12 = w^2 (31)"),
    ("DO2_W", 10.0, 2.0, 50.0, "rad/s", "SODO-2 (body rate) double pole w: kappa21 = 2 w, "
     "kappa22 = w^2 (51)"),
    ("DO3_W", 20.0, 4.0, 100.0, "rad/s", "SODO-3 (flapping) double pole w: kappa31 = 2 w, "
     "kappa32 = w^2 (65)"),
)

_OUTER_2023 = tuple(r for r in _SAFE_SODO if r[0] in (
    "K1_XY", "K1_Z", "K2_XY", "K2_Z", "KLAM1", "KLAM2", "KLAM3", "KLAM4", "KLAM5"))
_PPC6_INNER = (  # OURS (ppc_nn_6dof.PpcNn6DofGains), ranges as above
    ("KA", 3.0, 0.3, 15.0, "1/s", "Attitude gain K_A on the transformed errors (roll, pitch, "
     "yaw)"),
    ("KW_RP", 10.0, 2.0, 50.0, "1/s", "Body rate gain K_omega, roll and pitch rates"),
    ("KW_YAW", 8.0, 1.5, 50.0, "1/s", "Body rate gain K_omega, yaw rate"),
    ("KAB", 40.0, 8.0, 180.0, "1/s", "Flapping gains k_a, k_b (BLF loop)"),
    ("DO_VEL", 6.0, 0.0, 60.0, "1/s", "Disturbance observer gain, velocity; 0 = off"),
    ("DO_OMG", 10.0, 0.0, 100.0, "1/s", "Disturbance observer gain, body rates; 0 = off"),
    ("DO_FLAP", 20.0, 0.0, 200.0, "1/s", "Disturbance observer gain, flapping; 0 = off"),
)
_PPC6_FUNNEL = (  # reboot required, as the 2018 funnel
    ("RHO0", 0.3, 0.05, 1.5, "rad", "Prescribed performance rho_0 of the attitude errors"),
    ("RHOINF", 0.1, 0.01, 1.0, "rad", "Prescribed performance rho_inf of the attitude errors"),
    ("RHO_DECAY", 1.0, 0.05, 5.0, "1/s", "Prescribed performance decay rate l"),
)


def _rows(prefix: str, group: str, rows, start: int, reboot: bool = False) -> tuple[P, ...]:
    return tuple(P(f"{prefix}_{suffix}", default, lo, hi, unit, group, text, "float",
                   start + i, reboot_required=reboot)
                 for i, (suffix, default, lo, hi, unit, text) in enumerate(rows))


def _table() -> tuple[P, ...]:
    out: list[P] = []
    for prefix, group, rows, reboot in (
            ("PPC", "ctl_ppc_nn", _CASCADE_2018 + _PPC_ONLY, False),
            ("PPC", "ctl_ppc_nn", _FUNNEL_2018, True),
            ("BS", "ctl_backstepping", _CASCADE_2018, False),
            ("SSODO", "ctl_safe_sodo", _SAFE_SODO, False),
            ("PPC6", "ctl_ppc_nn_6dof", _OUTER_2023 + _PPC6_INNER, False),
            ("PPC6", "ctl_ppc_nn_6dof", _PPC6_FUNNEL, True)):
        out += _rows(prefix, group, rows, FIRST_INDEX + len(out), reboot)
    out.append(P("CTL_GAIN_RAMP_T", 2.0, 0.0, 30.0, "s", "control",
                 "A gain change applies as a smooth ramp over this time (0 = at once): a "
                 "step of a cascade gain is a step of a virtual control the filters "
                 "differentiate", "float", FIRST_INDEX + len(out)))
    return tuple(out)


GAIN_TABLE: tuple[P, ...] = _table()
"""The controllers' gain rows, in stable-index order."""


# -- the stability conditions between gains ---------------------------------------------------
def _faster(filter_name: str, loop_names: tuple[str, ...], why: str):
    """A rule: the filter gain ``filter_name`` (1/s) exceeds every loop gain of
    ``loop_names``."""
    def problem(g: Get, model: str | None) -> str | None:
        worst = max(loop_names, key=g)
        if g(filter_name) <= g(worst):
            return (f"{filter_name} {g(filter_name):g} 1/s must exceed {worst} "
                    f"{g(worst):g} 1/s ({why})")
        return None
    return Rule((filter_name,) + loop_names, problem, on_set=True)


def _filter_bandwidth(prefix: str):
    """1/tau_c above every loop gain of the 2018 cascade: the command filter's output must
    follow the virtual control faster than the loop that uses its derivative (command-filtered
    backstepping: J. A. Farrell, M. Polycarpou, M. Sharma, W. Dong, "Command filtered
    backstepping", IEEE TAC 54(6), 2009; the spec's 100/s against a largest gain of 20/s)."""
    names = tuple(f"{prefix}_{s}" for s, *_ in _CASCADE_2018 if s != "TAU_C")
    tau = f"{prefix}_TAU_C"

    def problem(g: Get, model: str | None) -> str | None:
        worst = max(names, key=g)
        if 1.0 / g(tau) <= g(worst):
            return (f"{tau} {g(tau):g} s: its bandwidth {1.0 / g(tau):g} 1/s must exceed "
                    f"{worst} {g(worst):g} 1/s (command filter faster than the loops)")
        return None
    return Rule((tau,) + names, problem, on_set=True)


def _funnel_shrinks(lo: str, hi: str):
    """rho_inf < rho_0: the prescribed-performance function decreases to its final bound
    (Bechlioulis and Rovithakis 2008; the 2018 paper's rho_0 = 15, rho_inf = 1)."""

    def problem(g: Get, model: str | None) -> str | None:
        if g(lo) >= g(hi):
            return f"{lo} {g(lo):g} must be below {hi} {g(hi):g} (a shrinking funnel)"
        return None
    return Rule((lo, hi), problem, on_set=True)


_DSC = ("dynamic surface control: a DSC filter faster than the loop it feeds, D. Swaroop, "
        "J. K. Hedrick, P. P. Yip, J. C. Gerdes, IEEE TAC 45(10), 2000")
GAIN_RULES: tuple[Rule, ...] = (
    _filter_bandwidth("PPC"),
    _filter_bandwidth("BS"),
    _funnel_shrinks("PPC_RHOINF_Z", "PPC_RHO0_Z"),
    _funnel_shrinks("PPC_RHOINF_ATT", "PPC_RHO0_ATT"),
    _funnel_shrinks("PPC6_RHOINF", "PPC6_RHO0"),
    # the 2023 cascade: K_lambda(i) filters the input of loop i (spec ma2023 section 6), whose
    # gain it must exceed; the spec's values keep 3-7x (section 9)
    _faster("SSODO_KLAM1", ("SSODO_K1_XY", "SSODO_K1_Z"), _DSC),
    _faster("SSODO_KLAM2", ("SSODO_K2_XY", "SSODO_K2_Z"), _DSC),
    _faster("SSODO_KLAM3", ("SSODO_K3",), _DSC),
    _faster("SSODO_KLAM4", ("SSODO_K4_RP", "SSODO_K4_YAW"), _DSC),
    _faster("SSODO_KLAM5", ("SSODO_K5",), _DSC),
    # the same on the 6-DOF 2018 ideas: lambda_Omega feeds the PPF attitude loop (K_A),
    # lambda_omega the body-rate loop (K_omega), lambda_alpha the flapping loop (k_a, k_b)
    _faster("PPC6_KLAM1", ("PPC6_K1_XY", "PPC6_K1_Z"), _DSC),
    _faster("PPC6_KLAM2", ("PPC6_K2_XY", "PPC6_K2_Z"), _DSC),
    _faster("PPC6_KLAM3", ("PPC6_KA",), _DSC),
    _faster("PPC6_KLAM4", ("PPC6_KW_RP", "PPC6_KW_YAW"), _DSC),
    _faster("PPC6_KLAM5", ("PPC6_KAB",), _DSC),
)
"""The gains' cross-field rules (``on_set``: a PARAM_SET that breaks one is refused)."""
