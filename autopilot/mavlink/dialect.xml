<?xml version="1.0"?>
<!-- heli-sitl's MAVLink dialect: what no standard message carries. Python code is generated from
     this file by pymavlink's own generator (autopilot/mavlink/codec.py); never edit the output.
     Message ids 52700-52709 are ours (private range, clear of the dialects pymavlink ships). -->
<mavlink>
  <include>development.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="HELI_CONSTRAINED_STATE">
      <description>Channels of HELI_SAFETY_STATE, in array order.</description>
      <entry value="0" name="HELI_CONSTRAINED_POS_N"><description>North position [m].</description></entry>
      <entry value="1" name="HELI_CONSTRAINED_POS_E"><description>East position [m].</description></entry>
      <entry value="2" name="HELI_CONSTRAINED_POS_D"><description>Down position [m].</description></entry>
      <entry value="3" name="HELI_CONSTRAINED_ROLL"><description>Roll [rad].</description></entry>
      <entry value="4" name="HELI_CONSTRAINED_PITCH"><description>Pitch [rad].</description></entry>
      <entry value="5" name="HELI_CONSTRAINED_YAW"><description>Yaw [rad].</description></entry>
      <entry value="6" name="HELI_CONSTRAINED_FLAP_A"><description>Longitudinal flapping [rad].</description></entry>
      <entry value="7" name="HELI_CONSTRAINED_FLAP_B"><description>Lateral flapping [rad].</description></entry>
    </enum>
    <enum name="HELI_DIST_LOOP">
      <description>Loop whose lumped disturbance a HELI_DIST_ESTIMATE carries.</description>
      <entry value="1" name="HELI_DIST_LOOP_TRANSLATION"><description>Translational acceleration, NED [m/s^2] (2023: d1; 2018: [v, r] channels, z up, in x and z).</description></entry>
      <entry value="2" name="HELI_DIST_LOOP_ROTATION"><description>Angular acceleration, FRD [rad/s^2] (2023: d2; 2018: [p, q]).</description></entry>
      <entry value="3" name="HELI_DIST_LOOP_FLAPPING"><description>Flapping rate [rad/s] (d3: a, b).</description></entry>
    </enum>
    <enum name="HELI_REFERENCE_FLAGS" bitmask="true">
      <description>Flags of a HELI_REFERENCE sample.</description>
      <entry value="1" name="HELI_REFERENCE_FLAGS_END"><description>The last sample of the stream: after its instant the vehicle stops waiting for samples and holds (OFFBOARD falls back to HOLD at the final reference).</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="52700" name="HELI_ROTOR_STATE">
      <description>Main-rotor flapping and the actuator positions, from the simulator (HIL link) or the autopilot's estimate (GCS links).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since boot).</field>
      <field type="float" name="flap_a" units="rad">Longitudinal flapping a (disc tilted aft positive).</field>
      <field type="float" name="flap_b" units="rad">Lateral flapping b (disc tilted right positive).</field>
      <field type="float[4]" name="actuator">Applied actuator positions in the model's input order and units (e.g. thrust N, or rad).</field>
    </message>
    <message id="52701" name="HELI_PPF_STATE">
      <description>Prescribed-performance and barrier-Lyapunov internals (Li, Chen, Wu 2018): errors, bounds, margins.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since boot).</field>
      <field type="float[4]" name="error">Tracking errors z (up, m), roll, pitch, yaw (rad).</field>
      <field type="float[4]" name="bound">Prescribed bounds rho(t), same order and units.</field>
      <field type="float[2]" name="flap_d" units="rad">Desired flapping a_d, b_d.</field>
      <field type="float[2]" name="blf_margin" units="rad">Barrier margins alpha_b - |e_a|, beta_b - |e_b|.</field>
      <field type="float[3]" name="nn_norm">Norms of the RBF weight matrices (Vr, pq, ab loops).</field>
      <extensions/>
      <field type="float[4]" name="bound_widening">Widening of each bound while the inputs saturate (saturation-aware variant ppc_nn_sat; same order and units): the controller keeps the error inside bound + bound_widening. NaN for a controller without one.</field>
    </message>
    <message id="52702" name="HELI_SAFETY_STATE">
      <description>Safe references and constraint margins (Ma, Chen, Wu 2023), per HELI_CONSTRAINED_STATE channel; NaN where a channel is unconstrained.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since boot).</field>
      <field type="float[8]" name="safe_ref">Safe reference x_s of each channel (m or rad).</field>
      <field type="float[8]" name="lower">Lower bound x_l(t).</field>
      <field type="float[8]" name="upper">Upper bound x_u(t).</field>
      <field type="float[8]" name="margin">Distance of the measured state to its nearer bound (negative: violated).</field>
      <field type="uint8_t[8]" name="spa_case">SPA case: 1 upper violation predicted, 2 lower, 3 normal, 0 not protected.</field>
      <extensions/>
      <field type="float[8]" name="predicted_crossing" units="s">Time until the controller predicts the channel crosses a bound it cannot hold (0: outside now); NaN where none is predicted or the controller does not predict.</field>
    </message>
    <message id="52703" name="HELI_DIST_ESTIMATE">
      <description>A disturbance observer's estimate and its rate.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since boot).</field>
      <field type="uint8_t" name="loop" enum="HELI_DIST_LOOP">Loop.</field>
      <field type="float[3]" name="estimate">Estimate (unused components NaN).</field>
      <field type="float[3]" name="estimate_rate">Estimate of its time derivative (NaN if the observer has none).</field>
    </message>
    <message id="52704" name="HELI_HIL_STATE">
      <description>The simulator's whole state at one instant, float precision, on the HIL link (plant to autopilot): one message per control period, the autopilot's clock and its feedback.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time since the plant started (the autopilot's clock).</field>
      <field type="float[4]" name="q">Attitude quaternion body (FRD) to local NED, w, x, y, z.</field>
      <field type="float[3]" name="rates" units="rad/s">Body angular rates p, q, r (FRD).</field>
      <field type="float[3]" name="pos_ned" units="m">Position north, east, down from home.</field>
      <field type="float[3]" name="vel_ned" units="m/s">Velocity north, east, down.</field>
      <field type="float[3]" name="acc_ned" units="m/s/s">Acceleration north, east, down over the last control period (kinematic: gravity not included).</field>
      <field type="float" name="flap_a" units="rad">Longitudinal flapping a (disc tilted aft positive).</field>
      <field type="float" name="flap_b" units="rad">Lateral flapping b (disc tilted right positive).</field>
      <field type="float[4]" name="actuator">Applied actuator positions (after the plant's magnitude and slew limits) in the model's input order and units.</field>
    </message>
    <message id="52705" name="HELI_REFERENCE">
      <description>One sample of a reference trajectory with the derivatives the controllers use, for the control instant time_usec, streamed ahead by a ground station (heli-gcs fly-scenario). OFFBOARD (and ALT_ATT, on a model without horizontal position) flies it as it is, unshaped; a control instant between samples takes the newest earlier sample extrapolated by its derivatives. Streamed ahead of the vehicle's clock, it is the same reference at every control instant as the in-process loop's; the vehicle holds its answer to the plant (every pacing mode but free running waits for it) until the stream covers its instant. Double precision: the controllers differentiate their reference, and float32 steps (15 um at 150 m) become noise in their commands.</description>
      <field type="uint64_t" name="time_usec" units="us">The control instant this sample is for (the vehicle's simulated time since boot).</field>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint8_t" name="flags" enum="HELI_REFERENCE_FLAGS" display="bitmask">Flags.</field>
      <field type="double[3]" name="pos_ned" units="m">Position north, east, down.</field>
      <field type="double[3]" name="vel_ned" units="m/s">Its rate.</field>
      <field type="double[3]" name="acc_ned" units="m/s/s">Its acceleration.</field>
      <field type="double[3]" name="euler" units="rad">Roll, pitch, yaw (ZYX Euler angles).</field>
      <field type="double[3]" name="euler_rate" units="rad/s">Their rates.</field>
      <field type="double[3]" name="euler_acc" units="rad/s/s">Their accelerations.</field>
    </message>
  </messages>
</mavlink>
