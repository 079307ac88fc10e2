<?xml version="1.0"?>
<mavlink>
  <!-- qdd-appliance: the force-controlled ultrasound end-effector (CubeMars AK60-6 QDD).
       Private dialect on top of common.xml. Regenerate the Python module with
       `python -m qdd_appliance.link.dialect.regenerate` after every edit; the test suite
       checks that the committed qdd.py matches this file.

       Private id range: messages 59900 - 59999, MAV_CMD 59900 - 59999.
       Why not 52000: mavlink/mavlink's all.xml allocates 52000 - 52099 to csAirLink and
       hands out new ranges upward from 52100, so the top of the unallocated window
       (just below storm32's 60000) is the least likely to collide. Why not
       MAV_CMD_USER_1..5 (31010 - 31014): there are only five, we need eight, and every
       id in 31000 - 31014 is already named in common.xml.

       Commands (COMMAND_LONG, target = the appliance's sysid/compid) share one
       parameter layout for params 5-7:
         param5  request id: an integer 1 .. 16777215 (exact in float32) chosen by the
                 sender, echoed in COMMAND_ACK.result_param2, so a retry over a slow link
                 can be recognised and is answered with the first result instead of
                 being executed twice. 0 or NaN: no id (then retries are not recognised).
         param6  expiry, high part: floor(E / 65536), an integer
         param7  expiry, low part: E - 65536 * param6, in [0, 65536), a multiple of
                 1/256 s
       where E is the UTC time (seconds since 1970-01-01, Unix time) after which the
       appliance must not execute the command. A float32 cannot carry Unix time (its
       step at 1.7e9 s is 128 s), but both parts are exact in float32: param6 is an
       integer below 2^24 (good until the year 36000) and param7 is below 2^16 with
       8 fractional bits, so E survives to 1/256 s (3.9 ms). Senders round E down to
       that step, so a command never lives longer than asked. A command whose expiry
       is missing (param6 and param7 both 0, or either NaN), malformed (param6 not a
       whole number in [0, 2^24), param7 outside [0, 65536)), or in the past when it
       arrives is answered MAV_RESULT_DENIED with QDD_CMD_REASON_NO_EXPIRY or
       QDD_CMD_REASON_EXPIRED in COMMAND_ACK.progress. The one exception is
       MAV_CMD_QDD_ESTOP: stopping is always safe (zero current on a backdrivable
       motor), so it is executed even when late or without an expiry.

       Force profiles (the setpoint as a function of time) go up in two parts, like a
       small, push-only mission upload. First the items: QDD_FORCE_PROFILE_ITEM, one per
       item, index 0 .. count-1 of one profile id (chosen by the sender, 1 .. 65534):
       item 0 is QDD_PROFILE_ITEM_START (param1: the start force), items 1 .. count-1 are
       its segments, at most 32 (count at most 33). Items are data, not commands: they
       change nothing and are not acknowledged; the appliance keeps those of at most 4
       profiles, of all senders (the oldest forgotten first). Then MAV_CMD_QDD_PLAY_PROFILE
       (param1: the profile id, param2: the CRC) is a command like any other (request
       id, expiry, time tag, signed when signing is on): its COMMAND_ACK says whether
       the whole profile arrived (every index once, one count, finite numbers, known
       kinds, unused params 0, the CRC right) and passed the appliance's own check
       against the safety bounds; a refusal is MAV_RESULT_DENIED, QDD_CMD_REASON_RANGE
       (QDD_CMD_REASON_STATE for the state), with the reason in the STATUSTEXT, and
       nothing moves. The CRC is MAVLink's CRC-16/MCRF4XX (X.25) over the items in index
       order, each as the 21 bytes little-endian uint16 profile_id, uint8 index, uint8
       count, uint8 kind, float param1..param4 (the count is in every item and under the
       CRC, so PLAY needs only the id and the CRC: params 3 and 4 stay the time tag). A
       PLAY uses up its items, accepted or not. MAV_CMD_QDD_STOP_PROFILE ends the one
       playing (the last setpoint holds); SET_FORCE, RELEASE, a trip end it too.
  -->
  <include>common.xml</include>
  <version>3</version>
  <enums>
    <enum name="QDD_STATE">
      <description>The appliance's state (HEARTBEAT.custom_mode, QDD_PROBE_STATE.state).</description>
      <entry value="0" name="QDD_STATE_BOOT">
        <description>Self-test: bus up, motor answers, profile matches, temperature sane. Zero current.</description>
      </entry>
      <entry value="1" name="QDD_STATE_STANDBY">
        <description>Zero current; waiting for MAV_CMD_QDD_ARM.</description>
      </entry>
      <entry value="2" name="QDD_STATE_ARMED">
        <description>Energised: approaching the surface at the approach speed.</description>
      </entry>
      <entry value="3" name="QDD_STATE_IN_CONTACT">
        <description>In contact: holding the force setpoint.</description>
      </entry>
      <entry value="4" name="QDD_STATE_RELEASING">
        <description>Ramping the force down (and retracting if asked), then STANDBY.</description>
      </entry>
      <entry value="5" name="QDD_STATE_FAULT">
        <description>Latched fault: zero current (or a release ramp to zero) until MAV_CMD_QDD_RESET_FAULT.</description>
      </entry>
    </enum>
    <enum name="QDD_LIMIT">
      <description>Which limit shaped the current command sent this tick (safety.faults.Limit: stable numbers).</description>
      <entry value="0" name="QDD_LIMIT_NONE">
        <description>The controller's command went out as it was (or nothing is energised).</description>
      </entry>
      <entry value="1" name="QDD_LIMIT_CURRENT">
        <description>control.max_current_a (or its damping headroom) clamped it.</description>
      </entry>
      <entry value="2" name="QDD_LIMIT_TEMP_DERATE">
        <description>The board temperature derates the current limit.</description>
      </entry>
      <entry value="3" name="QDD_LIMIT_I2T">
        <description>The winding's i2t cap.</description>
      </entry>
      <entry value="4" name="QDD_LIMIT_PUSH_CAP">
        <description>The stopping bound governs outward push near the force limit.</description>
      </entry>
      <entry value="5" name="QDD_LIMIT_END_ZONE">
        <description>Near the outer soft limit and moving out: no outward push.</description>
      </entry>
    </enum>
    <enum name="QDD_FAULT_FLAGS" bitmask="true">
      <description>Fault and interlock flags. A set flag is latched until reset, except TEMP_DERATE (a derating, not a trip).</description>
      <entry value="1" name="QDD_FAULT_FORCE_LIMIT">
        <description>The contact force exceeded its limit.</description>
      </entry>
      <entry value="2" name="QDD_FAULT_FORCE_RATE">
        <description>The contact force changed faster than its limit.</description>
      </entry>
      <entry value="4" name="QDD_FAULT_TRAVEL">
        <description>The probe left its allowed travel.</description>
      </entry>
      <entry value="8" name="QDD_FAULT_VELOCITY">
        <description>The probe moved faster than its limit.</description>
      </entry>
      <entry value="16" name="QDD_FAULT_OVER_TEMP">
        <description>The motor temperature reached its hard limit.</description>
      </entry>
      <entry value="32" name="QDD_FAULT_TEMP_DERATE">
        <description>The motor temperature is between its soft and hard limits: the current limit is derated. Not a trip.</description>
      </entry>
      <entry value="64" name="QDD_FAULT_MOTOR_ERROR">
        <description>The motor's status frame reported an error code.</description>
      </entry>
      <entry value="128" name="QDD_FAULT_STATUS_TIMEOUT">
        <description>No motor status frame arrived in time.</description>
      </entry>
      <entry value="256" name="QDD_FAULT_STATUS_FROZEN">
        <description>The motor's status frames stopped changing (a stuck encoder or firmware).</description>
      </entry>
      <entry value="512" name="QDD_FAULT_BUS_ERROR">
        <description>The CAN bus failed (bus-off, write error).</description>
      </entry>
      <entry value="1024" name="QDD_FAULT_ESTIMATOR">
        <description>The force estimator diverged or produced a non-finite value.</description>
      </entry>
      <entry value="2048" name="QDD_FAULT_FT_DISAGREE">
        <description>The FT300 and the force estimate disagree beyond their tolerance.</description>
      </entry>
      <entry value="4096" name="QDD_FAULT_FT_DROPOUT">
        <description>The FT300 stopped delivering samples.</description>
      </entry>
      <entry value="8192" name="QDD_FAULT_DEADLINES">
        <description>The control loop missed too many deadlines.</description>
      </entry>
      <entry value="16384" name="QDD_FAULT_LINK_LOSS">
        <description>The operator link was lost while energised.</description>
      </entry>
      <entry value="32768" name="QDD_FAULT_ESTOP">
        <description>An emergency stop was commanded.</description>
      </entry>
      <entry value="65536" name="QDD_FAULT_SELFTEST">
        <description>The boot self-test failed.</description>
      </entry>
      <entry value="131072" name="QDD_FAULT_SOFTWARE">
        <description>An unexpected exception in the control loop.</description>
      </entry>
      <entry value="262144" name="QDD_FAULT_CONFIG">
        <description>The configuration is invalid or does not match the hardware.</description>
      </entry>
      <entry value="524288" name="QDD_FAULT_FORCE_TRACKING">
        <description>In contact, the contact force stayed further from its setpoint than its bound for longer than its time: released.</description>
      </entry>
    </enum>
    <enum name="QDD_EVENT_CAUSE">
      <description>Why a QDD_EVENT happened; QDD_EVENT.text says it for people.</description>
      <entry value="0" name="QDD_EVENT_CAUSE_UNKNOWN">
        <description>Not classified; see the text.</description>
      </entry>
      <entry value="1" name="QDD_EVENT_CAUSE_COMMAND">
        <description>An operator command (value: the MAV_CMD id).</description>
      </entry>
      <entry value="2" name="QDD_EVENT_CAUSE_FAULT">
        <description>An interlock tripped (fault_flags: which; value: the offending value).</description>
      </entry>
      <entry value="3" name="QDD_EVENT_CAUSE_SELFTEST">
        <description>The boot self-test finished.</description>
      </entry>
      <entry value="4" name="QDD_EVENT_CAUSE_CONTACT">
        <description>Contact with the surface was detected (value: force, N).</description>
      </entry>
      <entry value="5" name="QDD_EVENT_CAUSE_RELEASED">
        <description>A release ramp finished.</description>
      </entry>
      <entry value="6" name="QDD_EVENT_CAUSE_RESET">
        <description>Latched faults were reset.</description>
      </entry>
      <entry value="7" name="QDD_EVENT_CAUSE_DERATE">
        <description>A derating started or ended (value: the current limit, A).</description>
      </entry>
      <entry value="8" name="QDD_EVENT_CAUSE_SHUTDOWN">
        <description>The appliance is stopping.</description>
      </entry>
    </enum>
    <enum name="QDD_CMD_REASON">
      <description>Why a command was not accepted: COMMAND_ACK.progress (result_param1) when the result is MAV_RESULT_DENIED, MAV_RESULT_TEMPORARILY_REJECTED or MAV_RESULT_FAILED.</description>
      <entry value="0" name="QDD_CMD_REASON_NONE">
        <description>No reason given.</description>
      </entry>
      <entry value="1" name="QDD_CMD_REASON_EXPIRED">
        <description>The command arrived after its expiry (params 6 and 7).</description>
      </entry>
      <entry value="2" name="QDD_CMD_REASON_NO_EXPIRY">
        <description>The command carries no expiry, or a malformed one.</description>
      </entry>
      <entry value="3" name="QDD_CMD_REASON_STATE">
        <description>Not allowed in the present state.</description>
      </entry>
      <entry value="4" name="QDD_CMD_REASON_RANGE">
        <description>A parameter is out of range or not finite (result_param2 stays the request id).</description>
      </entry>
      <entry value="5" name="QDD_CMD_REASON_FAULT">
        <description>A fault is latched, or its condition persists (for RESET_FAULT).</description>
      </entry>
      <entry value="6" name="QDD_CMD_REASON_BUSY">
        <description>The same command is still in progress.</description>
      </entry>
      <entry value="7" name="QDD_CMD_REASON_SUPERSEDED">
        <description>A time-tagged command waiting for its time was superseded by a newer command of the same kind (MAV_RESULT_DENIED), or cancelled by an emergency stop; it never runs.</description>
      </entry>
    </enum>
    <enum name="QDD_ZERO_TARGET">
      <description>What MAV_CMD_QDD_SET_ZERO zeroes (param1).</description>
      <entry value="1" name="QDD_ZERO_TARGET_FORCE">
        <description>Tare: the present force reading (FT300 bias and estimator offset) becomes zero. The probe must be out of contact.</description>
      </entry>
      <entry value="2" name="QDD_ZERO_TARGET_POSITION">
        <description>The present probe position becomes the origin of travel.</description>
      </entry>
    </enum>
    <enum name="QDD_PROFILE_ITEM">
      <description>The kind of a QDD_FORCE_PROFILE_ITEM (control/forceprofile.py's segments). Unused params must be 0.</description>
      <entry value="1" name="QDD_PROFILE_ITEM_START">
        <description>Item 0, and only item 0: param1 the force the profile starts from (N).</description>
      </entry>
      <entry value="2" name="QDD_PROFILE_ITEM_HOLD">
        <description>Hold the force: param1 duration (s, > 0).</description>
      </entry>
      <entry value="3" name="QDD_PROFILE_ITEM_RAMP">
        <description>Linearly to param1 (N) over param2 (s, > 0).</description>
      </entry>
      <entry value="4" name="QDD_PROFILE_ITEM_STEP">
        <description>To param1 (N) at the rate param2 (N/s, > 0).</description>
      </entry>
      <entry value="5" name="QDD_PROFILE_ITEM_SINE">
        <description>About the force it starts from: amplitude param1 (N), frequency param2 (Hz, > 0), duration param3 (s, > 0).</description>
      </entry>
      <entry value="6" name="QDD_PROFILE_ITEM_BREATHING">
        <description>Breathing-synchronised: param1 (N) within param3 degrees (0 .. 360) of phase param2 (deg) of the breathing cycle, for param4 (s, > 0).</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <description>The appliance's commands (COMMAND_LONG). Params 5-7 are the same for all: request id and expiry, as documented at the top of qdd.xml.</description>
      <entry value="59900" name="MAV_CMD_QDD_ARM" hasLocation="false" isDestination="false">
        <description>STANDBY to ARMED: energise and approach the surface; hold the setpoint once in contact.</description>
        <param index="1" label="Force" units="N">Force setpoint to hold once in contact. NaN: keep the present setpoint.</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59901" name="MAV_CMD_QDD_DISARM" hasLocation="false" isDestination="false">
        <description>Zero current at once and go to STANDBY (from ARMED, IN_CONTACT or RELEASING).</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59902" name="MAV_CMD_QDD_SET_FORCE" hasLocation="false" isDestination="false">
        <description>Change the force setpoint (ARMED or IN_CONTACT).</description>
        <param index="1" label="Force" units="N">New force setpoint; outside the configured range: DENIED, QDD_CMD_REASON_RANGE.</param>
        <param index="2" label="Ramp" units="s">Time to ramp to the new setpoint. NaN: the configured default.</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59903" name="MAV_CMD_QDD_RELEASE" hasLocation="false" isDestination="false">
        <description>Ramp the force down to zero (RELEASING), then STANDBY. The probe stays where the tissue pushes it.</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59904" name="MAV_CMD_QDD_RETRACT" hasLocation="false" isDestination="false">
        <description>Release as MAV_CMD_QDD_RELEASE, then move the probe to the retracted end of travel, then STANDBY.</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59905" name="MAV_CMD_QDD_ESTOP" hasLocation="false" isDestination="false">
        <description>Emergency stop: zero current at once and latch FAULT with QDD_FAULT_ESTOP. Executed even when expired or without an expiry.</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3">Reserved (0): never time-tagged; it cancels every command waiting for its time tag</param>
        <param index="4">Reserved (0)</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s). Not checked for this command.</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536). Not checked for this command.</param>
      </entry>
      <entry value="59906" name="MAV_CMD_QDD_RESET_FAULT" hasLocation="false" isDestination="false">
        <description>FAULT to STANDBY: clear the latched faults whose conditions have gone. If one persists: DENIED, QDD_CMD_REASON_FAULT.</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59907" name="MAV_CMD_QDD_SET_ZERO" hasLocation="false" isDestination="false">
        <description>Zero the force reading or the position (STANDBY only).</description>
        <param index="1" label="Target" enum="QDD_ZERO_TARGET">What to zero; other values: DENIED, QDD_CMD_REASON_RANGE.</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59908" name="MAV_CMD_QDD_PLAY_PROFILE" hasLocation="false" isDestination="false">
        <description>Play the force profile uploaded as QDD_FORCE_PROFILE_ITEMs (see the top of qdd.xml), in contact (loaded in STANDBY or ARMED, it starts at contact). Refused, naming why, if an item is missing, repeated with other contents, malformed, or the CRC differs, or if the profile breaks the safety bounds: then nothing moves. A playing one is replaced.</description>
        <param index="1" label="Profile id">The items' profile_id (integer 1..65534).</param>
        <param index="2" label="CRC">CRC-16/MCRF4XX of the items (integer 0..65535).</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
      <entry value="59909" name="MAV_CMD_QDD_STOP_PROFILE" hasLocation="false" isDestination="false">
        <description>End the force profile playing, if any: the setpoint it reached holds. A time-tagged PLAY_PROFILE waiting is superseded by it.</description>
        <param index="1">Reserved (0)</param>
        <param index="2">Reserved (0)</param>
        <param index="3" label="Not before high">Time tag: floor(T / 65536), T = not before, Unix time (s); 0 with param4 0: at once. A command waits for T (acked IN_PROGRESS), and a newer one of its kind supersedes it.</param>
        <param index="4" label="Not before low" units="s">T - 65536 * param3, in [0, 65536), multiple of 1/256 s.</param>
        <param index="5" label="Request id">Request id (integer 1..16777215; 0: none), echoed in COMMAND_ACK.result_param2.</param>
        <param index="6" label="Expiry high">floor(E / 65536), E = expiry, Unix time (s).</param>
        <param index="7" label="Expiry low" units="s">E - 65536 * param6, in [0, 65536), multiple of 1/256 s.</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="59900" name="QDD_PROBE_STATE">
      <description>The probe's state, sent at about 100 Hz (a decimated view of the 1 kHz loop).</description>
      <field type="uint64_t" name="time_boot_us" units="us">Time since the appliance started (monotonic clock).</field>
      <field type="float" name="force_setpoint" units="N">Force setpoint.</field>
      <field type="float" name="force" units="N">Estimated contact force.</field>
      <field type="float" name="force_std" units="N">Standard deviation of the force estimate.</field>
      <field type="float" name="force_ft" units="N" invalid="NaN">Force measured by the FT300; NaN when there is no sensor or no fresh sample.</field>
      <field type="float" name="position" units="mm">Probe position along the rail (from the encoder).</field>
      <field type="float" name="velocity" units="mm/s">Probe velocity.</field>
      <field type="float" name="position_std" units="mm">Standard deviation of the position estimate.</field>
      <field type="float" name="current_cmd" units="A">Motor current commanded.</field>
      <field type="float" name="current" units="A">Motor current measured.</field>
      <field type="float" name="temperature" units="degC">Motor (driver board) temperature.</field>
      <field type="uint8_t" name="state" enum="QDD_STATE">State.</field>
      <field type="uint32_t" name="fault_flags" enum="QDD_FAULT_FLAGS" display="bitmask">Fault flags latched.</field>
      <field type="float" name="loop_rate" units="Hz">Achieved control loop rate.</field>
      <field type="uint32_t" name="missed_deadlines">Control loop deadlines missed since start.</field>
      <extensions/>
      <field type="uint8_t" name="active_limit" enum="QDD_LIMIT">Which limit shaped the command sent.</field>
      <field type="uint16_t" name="profile_id" invalid="0">The force profile playing: its MAV_CMD_QDD_PLAY_PROFILE id; 65535: one loaded on the appliance itself; 0: none.</field>
      <field type="uint8_t" name="profile_segment" invalid="UINT8_MAX">Its segment playing (0: the first); the segment count once past the end (the last force holds); UINT8_MAX: none playing.</field>
      <field type="float" name="profile_time" units="s" invalid="NaN">Time into that segment (past the end: since the end); NaN: none playing, or waiting for contact.</field>
    </message>
    <message id="59901" name="QDD_LOOP_STATS">
      <description>Control loop statistics over the last interval, sent at about 1 Hz.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the appliance started (monotonic clock).</field>
      <field type="float" name="rate" units="Hz">Achieved loop rate.</field>
      <field type="uint32_t" name="missed">Deadlines missed since start.</field>
      <field type="float" name="jitter_median" units="us">Median wake-up lateness.</field>
      <field type="float" name="jitter_p99" units="us">99th percentile wake-up lateness.</field>
      <field type="float" name="jitter_max" units="us">Largest wake-up lateness.</field>
      <field type="float" name="compute_median" units="us">Median compute time of a tick.</field>
      <field type="float" name="compute_p99" units="us">99th percentile compute time of a tick.</field>
      <field type="float" name="can_frames" units="Hz">CAN frames per second (both directions).</field>
      <field type="float" name="bus_load" units="%">CAN bus load.</field>
      <field type="uint32_t" name="telemetry_drops">Telemetry records dropped (outbox full) since start.</field>
    </message>
    <message id="59902" name="QDD_HIGH_LATENCY">
      <description>A compact summary for a high-latency link, in the spirit of HIGH_LATENCY2: it replaces HEARTBEAT, QDD_PROBE_STATE and QDD_LOOP_STATS there. Values saturate at their type's range (they never wrap).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the appliance started (monotonic clock).</field>
      <field type="uint8_t" name="state" enum="QDD_STATE">State.</field>
      <field type="uint32_t" name="fault_flags" enum="QDD_FAULT_FLAGS" display="bitmask">Fault flags latched.</field>
      <field type="int16_t" name="force_setpoint" units="cN" invalid="INT16_MIN">Force setpoint (saturates at +-32767; INT16_MIN: unknown).</field>
      <field type="int16_t" name="force_mean" units="cN" invalid="INT16_MIN">Mean estimated force over the interval (saturates at +-32767; INT16_MIN: unknown).</field>
      <field type="int16_t" name="force_max" units="cN" invalid="INT16_MIN">Largest estimated force over the interval (saturates at +-32767; INT16_MIN: unknown).</field>
      <field type="uint16_t" name="position" units="um" invalid="UINT16_MAX">Probe position at the end of the interval (saturates at 0 and 65534; UINT16_MAX: unknown).</field>
      <field type="int8_t" name="temperature" units="degC" invalid="INT8_MIN">Motor temperature at the end of the interval (saturates at +-127; INT8_MIN: unknown).</field>
      <field type="uint16_t" name="events">Events (QDD_EVENT) during the interval (saturates at 65535).</field>
      <field type="uint32_t" name="last_event_seq">seq of the latest QDD_EVENT (0: none yet), so a receiver can ask for what it missed.</field>
      <field type="uint16_t" name="last_command" enum="MAV_CMD">The last command received (0: none).</field>
      <field type="uint32_t" name="last_command_id">Its request id (param5).</field>
      <field type="uint8_t" name="last_command_result" enum="MAV_RESULT">Its result.</field>
    </message>
    <message id="59903" name="QDD_EVENT">
      <description>A state change or fault, kept in the appliance's event history. seq increases by one per event, so a late joiner can see a gap.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the appliance started (monotonic clock).</field>
      <field type="uint32_t" name="seq">Event number: 1 for the first event since start, then +1 per event.</field>
      <field type="uint8_t" name="from_state" enum="QDD_STATE">State before.</field>
      <field type="uint8_t" name="to_state" enum="QDD_STATE">State after.</field>
      <field type="uint32_t" name="fault_flags" enum="QDD_FAULT_FLAGS" display="bitmask">Fault flags latched after the event.</field>
      <field type="uint8_t" name="cause" enum="QDD_EVENT_CAUSE">Why.</field>
      <field type="float" name="value" invalid="NaN">The offending or requested value, if any (units by cause); NaN: none.</field>
      <field type="float" name="force" units="N" invalid="NaN">Estimated contact force at the event; NaN: unknown.</field>
      <field type="float" name="position" units="mm" invalid="NaN">Probe position at the event; NaN: unknown.</field>
      <field type="char[50]" name="text">What happened, for people (UTF-8, not null-terminated when 50 bytes).</field>
    </message>
    <message id="59904" name="QDD_CENTRING_REQUEST">
      <description>Travel centring: the probe's stroke has drifted toward an end of its travel; the arm should move the end-effector along the probe axis by distance to bring it back to mid-travel. Advisory, never a safety function. Sent at most a few times a second while active, then once with urgency 0 when centred (also on the JSON key qdd/D/arm/centring).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the appliance started (monotonic clock).</field>
      <field type="uint32_t" name="seq">Request number: 1 for the first since start, then +1 per message; act on each seq once.</field>
      <field type="float" name="distance" units="m">Signed distance to move the end-effector along the probe axis from where it is now (what the appliance asked before and has not seen yet is already taken off): positive toward the tissue (the probe is extended), negative away from it; 0 with urgency 0.</field>
      <field type="uint8_t" name="urgency">0: centred (clear: hold where you are), 1: advisory, 2: urgent (the probe is near an end of its travel).</field>
      <field type="float" name="position" units="m" invalid="NaN">The probe's position estimate along its travel (0: retracted).</field>
      <field type="float" name="travel" units="m">The travel the centring keeps the probe within.</field>
    </message>
    <message id="59905" name="QDD_FORCE_PROFILE_ITEM">
      <description>One item of a force profile upload (see the top of qdd.xml); played by MAV_CMD_QDD_PLAY_PROFILE.</description>
      <field type="uint8_t" name="target_system">System id of the appliance.</field>
      <field type="uint8_t" name="target_component">Component id of the appliance.</field>
      <field type="uint16_t" name="profile_id">Profile id, chosen by the sender (1..65534), the same in every item of one profile.</field>
      <field type="uint8_t" name="index">Item number: 0 (QDD_PROFILE_ITEM_START) .. count-1.</field>
      <field type="uint8_t" name="count">Items in the profile: 2..33 (the start and 1..32 segments), the same in every item.</field>
      <field type="uint8_t" name="kind" enum="QDD_PROFILE_ITEM">What the item is; its params as the enum says.</field>
      <field type="float" name="param1">First parameter (by kind).</field>
      <field type="float" name="param2">Second parameter (by kind; unused: 0).</field>
      <field type="float" name="param3">Third parameter (by kind; unused: 0).</field>
      <field type="float" name="param4">Fourth parameter (by kind; unused: 0).</field>
    </message>
  </messages>
</mavlink>
