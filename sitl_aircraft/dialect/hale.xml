<?xml version="1.0"?>
<mavlink>
  <!-- HALE ground-station planner dialect (sitl_aircraft / gcs_planner).                     -->
  <!-- Message ID range: 54000 - 54099 (free in every dialect shipped with pymavlink 2.4.50:  -->
  <!-- cubepilot uses 50000-50099, ASLUAV/others 52000-52001 and 60000+).                     -->
  <!-- Units are SI on the wire for the HALE_* messages (m, m/s, rad, N, W, J), the           -->
  <!-- frame is local north-east-up about the station centre, heading clockwise from north.  -->
  <!-- Regenerate hale.py with: python sitl_aircraft/dialect/generate.py-->
  <include>common.xml</include>
  <version>1</version>
  <dialect>54</dialect>
  <enums>
    <enum name="HALE_PLAN_RESULT">
      <description>Result of a plan upload (HALE_PLAN_ACK.result).</description>
      <entry value="0" name="HALE_PLAN_RESULT_ACCEPTED">
        <description>Plan complete and valid; it replaces the active plan at its t0.</description>
      </entry>
      <entry value="1" name="HALE_PLAN_RESULT_NAN_OR_INF">
        <description>A state or control is NaN or infinite.</description>
      </entry>
      <entry value="2" name="HALE_PLAN_RESULT_OUT_OF_LIMITS">
        <description>A control is outside the flight envelope (thrust, alpha, bank) or a state is outside the plausible range.</description>
      </entry>
      <entry value="3" name="HALE_PLAN_RESULT_START_IN_PAST">
        <description>t0 is older than the allowed plan age, or the plan has already ended.</description>
      </entry>
      <entry value="4" name="HALE_PLAN_RESULT_MISSING_CHUNKS">
        <description>Chunks are missing (missing_mask); resend those. The partial plan is kept.</description>
      </entry>
      <entry value="5" name="HALE_PLAN_RESULT_DUPLICATE_OR_INCONSISTENT">
        <description>A chunk repeats another with different content, or its header disagrees with the other chunks of the plan.</description>
      </entry>
      <entry value="6" name="HALE_PLAN_RESULT_UNKNOWN_PLAN">
        <description>Plan id 0 (reserved), or older than the active plan (ids must increase).</description>
      </entry>
      <entry value="7" name="HALE_PLAN_RESULT_TOO_LONG">
        <description>More chunks or a longer horizon than the vehicle accepts.</description>
      </entry>
      <entry value="8" name="HALE_PLAN_RESULT_BAD_TIMING">
        <description>dt out of range or next_due outside (t0, t_end].</description>
      </entry>
      <entry value="9" name="HALE_PLAN_RESULT_BAD_SIGNATURE">
        <description>Reserved: unsigned or wrongly signed plan chunk (such chunks are dropped and counted, not acknowledged).</description>
      </entry>
    </enum>
    <enum name="HALE_STATE_FLAGS" bitmask="true">
      <description>Flags of HALE_STATE.flags.</description>
      <entry value="1" name="HALE_STATE_FLAG_BATTERY_EMPTY">
        <description>Battery empty: no thrust, the aircraft glides.</description>
      </entry>
      <entry value="2" name="HALE_STATE_FLAG_FAILSAFE">
        <description>Failsafe LOITER active (plan run-out, plan timeout or ground-station heartbeat loss).</description>
      </entry>
      <entry value="4" name="HALE_STATE_FLAG_RADIUS_BREACH">
        <description>Outside the station radius now.</description>
      </entry>
      <entry value="8" name="HALE_STATE_FLAG_ALTITUDE_BREACH">
        <description>Outside the altitude band now.</description>
      </entry>
      <entry value="16" name="HALE_STATE_FLAG_LOCKSTEP_HOLD">
        <description>Lockstep: the clock is held waiting for the next plan.</description>
      </entry>
      <entry value="32" name="HALE_STATE_FLAG_PLAN_ACTIVE">
        <description>A plan covers the current time and is being followed.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="54000" name="HALE_PLAN_CHUNK">
      <description>One chunk of a time-tagged plan: up to 6 consecutive nodes. Node i is at t0 + i dt. Controls of node i are held on [t_i, t_{i+1}); the last node of a plan carries states only (its controls are ignored, send 0). Chunk k holds nodes 6k .. 6k + node_count - 1.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint32_t" name="plan_id">Plan id, increasing, 0 is reserved.</field>
      <field type="uint16_t" name="chunk_index">Index of this chunk, 0-based.</field>
      <field type="uint16_t" name="chunk_count">Number of chunks of the plan.</field>
      <field type="uint64_t" name="t0_us" units="us">Vehicle time (UNIX) of node 0.</field>
      <field type="uint32_t" name="dt_ms" units="ms">Time between nodes.</field>
      <field type="uint64_t" name="next_due_us" units="us">Vehicle time (UNIX) when the next plan is due; lockstep holds the clock there.</field>
      <field type="uint16_t" name="node_total">Number of nodes of the plan (N+1 for N control intervals).</field>
      <field type="uint16_t" name="first_node">Index of the first node in this chunk.</field>
      <field type="uint8_t" name="node_count">Number of nodes in this chunk (1-6).</field>
      <field type="float[6]" name="thrust" units="N">Thrust.</field>
      <field type="float[6]" name="alpha" units="rad">Angle of attack.</field>
      <field type="float[6]" name="bank" units="rad">Bank angle, positive right wing down.</field>
      <field type="float[6]" name="x" units="m">North position about the station centre.</field>
      <field type="float[6]" name="y" units="m">East position about the station centre.</field>
      <field type="float[6]" name="h" units="m">Altitude.</field>
      <field type="float[6]" name="V" units="m/s">Airspeed.</field>
      <field type="float[6]" name="gamma" units="rad">Flight-path angle.</field>
      <field type="float[6]" name="psi" units="rad">Heading, clockwise from north.</field>
    </message>
    <message id="54001" name="HALE_PLAN_ACK">
      <description>Answer to a plan upload: accepted, or rejected with a reason. With MISSING_CHUNKS the mask tells which chunks to resend.</description>
      <field type="uint8_t" name="target_system">System ID of the plan's sender.</field>
      <field type="uint8_t" name="target_component">Component ID of the plan's sender.</field>
      <field type="uint32_t" name="plan_id">Plan id.</field>
      <field type="uint8_t" name="result" enum="HALE_PLAN_RESULT">Result.</field>
      <field type="uint16_t" name="chunk_count">Number of chunks the vehicle expects (0 if unknown).</field>
      <field type="uint64_t" name="missing_mask">Bit k set: chunk k missing (chunks 0-63).</field>
      <field type="uint32_t" name="active_plan_id">Plan id the vehicle flies now (0: none).</field>
    </message>
    <message id="54002" name="HALE_STATE">
      <description>Full vehicle state in SI for the planner, without the rounding of the standard messages.</description>
      <field type="uint64_t" name="time_unix_us" units="us">Vehicle time (simulated UTC).</field>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since vehicle start.</field>
      <field type="double" name="x" units="m">North position about the station centre.</field>
      <field type="double" name="y" units="m">East position about the station centre.</field>
      <field type="double" name="h" units="m">Altitude.</field>
      <field type="float" name="V" units="m/s">Airspeed.</field>
      <field type="float" name="gamma" units="rad">Flight-path angle.</field>
      <field type="float" name="psi" units="rad">Heading, clockwise from north, wrapped to [0, 2 pi).</field>
      <field type="double" name="E_batt" units="J">Battery energy.</field>
      <field type="float" name="P_solar" units="W">Solar power in (mean over the last step).</field>
      <field type="float" name="P_required" units="W">Propulsion plus payload power (mean over the last step).</field>
      <field type="float" name="P_battery" units="W">Battery power, positive charging.</field>
      <field type="float" name="P_curtailed" units="W">Solar power curtailed (battery full).</field>
      <field type="float" name="mu" units="">Obliquity of the sun on the wing.</field>
      <field type="float" name="thrust_cmd" units="N">Commanded thrust.</field>
      <field type="float" name="alpha_cmd" units="rad">Commanded angle of attack.</field>
      <field type="float" name="bank_cmd" units="rad">Commanded bank.</field>
      <field type="float" name="thrust" units="N">Thrust produced (less than commanded on an empty battery).</field>
      <field type="float" name="alpha" units="rad">Angle of attack flown.</field>
      <field type="float" name="bank" units="rad">Bank flown.</field>
      <field type="uint32_t" name="custom_mode">Mode (ArduPlane numbers: 12 LOITER, 15 GUIDED, 16 INITIALISING).</field>
      <field type="uint32_t" name="active_plan_id">Plan being flown (0: none).</field>
      <field type="uint32_t" name="radius_breaches">Number of station-radius breaches so far.</field>
      <field type="uint32_t" name="altitude_breaches">Number of altitude-band breaches so far.</field>
      <field type="uint16_t" name="flags" enum="HALE_STATE_FLAGS" display="bitmask">HALE_STATE_FLAGS.</field>
    </message>
  </messages>
</mavlink>
