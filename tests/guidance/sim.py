"""Test helper: the real plant of a ground-start scenario, and a loop that ticks a Vehicle.

The plant comes from ``load_scenario("sitl_six_dof" / "sitl_flapping")`` (at rest on the
ground at home, zero thrust) and the plant process's own ground contact
(``sitl_plant.ground.GroundContact``) is applied after each control period, as the plant
process does.

``make_sim(..., ground="clamp")`` instead applies a simpler clamp, TEST HELPER ONLY: a vehicle
that sinks below the ground is put back on it level, with no downward or horizontal velocity
and no body rates; it is free whenever it is above the ground (rotor flapping always free).
The safe SODO tracker takes off cleanly with either ground, in calm air and in the scenario's
light gusts now that the scenario frees the cyclic slew (its observers integrate the commanded
input; see sitl_six_dof.toml).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.control.base import VehicleState
from autopilot.snapshot import GeoOrigin
from autopilot.vehicle import Vehicle
from sitl_plant.disturbances import Constant
from sitl_plant.ground import GroundContact
from sitl_plant.plant import Plant
from sitl_plant.scenario import load_scenario

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
GROUND_SCENARIO = {"six_dof": "sitl_six_dof", "flapping_attitude": "sitl_flapping"}


class GroundClamp:
    """The simple test-only ground (see the module docstring), GroundContact's interface."""

    HELD_ZERO = ("vel_n_mps", "vel_e_mps", "phi_rad", "theta_rad", "p_radps", "q_radps",
                 "r_radps")

    def __init__(self, model):
        names = model.state_names
        self._d, self._vd = names.index("pos_d_m"), names.index("vel_d_mps")
        self._zero = [names.index(n) for n in self.HELD_ZERO if n in names]

    def apply(self, t_us, x, u_applied):
        if x[self._d] <= 0.0:
            return x, None
        x = np.array(x, dtype=float)
        x[self._d] = 0.0
        x[self._vd] = min(x[self._vd], 0.0)
        x[self._zero] = 0.0
        return x, None


@dataclass
class Sim:
    """A vehicle flying a real plant in-process at ``control_period_us``."""

    vehicle: Vehicle
    plant: Plant
    control_period_us: int
    ground: GroundContact | GroundClamp | None = None
    events: list = field(default_factory=list)
    reached: list = field(default_factory=list)
    ground_events: list = field(default_factory=list)
    log_t_s: list = field(default_factory=list)
    log_pos: list = field(default_factory=list)
    log_ref: list = field(default_factory=list)
    log_flap: list = field(default_factory=list)
    log_euler: list = field(default_factory=list)
    log_euler_ref: list = field(default_factory=list)

    def state(self) -> VehicleState:
        return self.plant.vehicle_state()

    def tick(self) -> None:
        s = self.plant.vehicle_state()
        cmd = self.vehicle.tick(self.plant.t_us, s)
        self.events += self.vehicle.drain_events()
        self.reached += self.vehicle.drain_reached()
        ref = self.vehicle.reference
        self.log_t_s.append(self.plant.t_s)
        self.log_pos.append(np.array(s.pos_ned_m))
        self.log_flap.append(np.array(s.flap_rad))
        self.log_euler.append(np.array(s.euler_rad))
        self.log_ref.append(None if ref is None else np.array(ref.pos_ned_m))
        self.log_euler_ref.append(None if ref is None else np.array(ref.euler_rad))
        self.plant.step(cmd.u, self.control_period_us)
        if self.ground is not None:
            self.plant.x, event = self.ground.apply(self.plant.t_us, self.plant.x,
                                                    self.plant.u_applied)
            if event is not None:
                self.ground_events.append(event)

    def run_for(self, duration_s: float) -> None:
        for _ in range(int(round(duration_s * 1e6 / self.control_period_us))):
            self.tick()

    def run_until(self, cond, timeout_s: float, what: str) -> float:
        """Tick until ``cond(sim)``; fail loudly with ``what`` after ``timeout_s`` sim time."""
        t0 = self.plant.t_s
        while not cond(self):
            if self.plant.t_s - t0 > timeout_s:
                texts = [t for _, t in self.events[-10:]]
                raise AssertionError(f"timeout after {timeout_s} s sim waiting for {what}; "
                                     f"pos {self.state().pos_ned_m}, mode {self.vehicle.mode}, "
                                     f"recent events {texts}")
            self.tick()
        return self.plant.t_s - t0

    def texts(self) -> list[str]:
        return [t for _, t in self.events]


def make_sim(model_name: str, controller: str, params: dict | None = None, bounds=None,
             attitude_reference=None, ground: str = "scenario", calm: bool = False) -> Sim:
    """A vehicle on the ground-start scenario's plant, with one tick done (a state received);
    ``ground`` "scenario" (the plant process's contact) or "clamp" (see the docstring);
    ``calm`` removes the scenario's gusts."""
    sc = load_scenario(GROUND_SCENARIO[model_name])
    plant = sc.make_plant()
    if calm:
        plant.disturbance = Constant(np.zeros(sc.model.n_dist))
    plant.u_applied = np.zeros_like(plant.u_applied)  # as the plant process starts: rotor idle
    if ground == "scenario":
        contact = GroundContact.for_start(sc.model, sc.kernel_params(), plant.x)
        plant.x = contact.start(plant.x, plant.u_applied)
    else:
        contact = GroundClamp(sc.model)
    v = Vehicle(model_name, controller, params or {}, ORIGIN, bounds=bounds,
                attitude_reference=attitude_reference)
    sim = Sim(v, plant, sc.control_period_us, contact)
    sim.tick()
    return sim
