(* ==========================================================================================
   REFERENCE ONLY -- NOT PRODUCTION CODE, NOT SAFETY CODE, NOT COMPILED OR TESTED ON A PLC.

   A skeleton of the PLC side of the deltaplan PLC interface 1.2 (docs/plc-interface.md), in
   IEC 61131-3 Structured Text (3rd edition, object-oriented: METHODs of a FUNCTION_BLOCK), in
   the style of TwinCAT 3 / CODESYS. It shows the logic a PLC programmer has to implement:
   the state machine, the chunked upload with the CRC-32 check at Commit, the refusal of bad
   chunks, the checks at Commit, the heartbeat watchdog, Start / Stop / Abort, progress
   (CurrentIndex) and the trace; and the optional streaming mode of 1.2 (docs/plc-interface.md,
   "Streaming mode"): the ring buffer of setpoints (BeginStream / StreamWrite / EndStream),
   StreamState, the low-water mark and the feed hold. It does not show the motion control
   itself (the five axes take SetPositions / SetVelocities every cycle as their position /
   velocity setpoints) nor the safety functions (e-stop, STO / SS1 stay in the drives and the safety controller).

   What is controller-specific and left to the integrator:
   - Exposing the variables and methods over OPC UA. TwinCAT: {attribute 'OPC.UA.DA' := '1'}
     on the variables, {attribute 'TcRpcEnable' := '1'} on the methods; the node ids the
     server gives them go into a node map (docs/plc-interface.md, "Node-id mapping"). The
     names here are the interface's browse names, so a map needs only the node ids.
   - How a method's result becomes the call's OPC UA status code. Here every method returns
     the status code (UDINT, 0 = Good, the UA_* constants below); where the controller's
     server cannot answer a call with a Bad status, the gateway cannot see a refusal.
   - How a variable-length array argument (Positions, Velocities) reaches a method. Here it
     is an ARRAY[*] OF LREAL (VAR_IN_OUT, read with LOWER_BOUND / UPPER_BOUND).
   - Execution time. The methods run outside the motion cycle (the OPC UA server's context)
     and must not race the cyclic body: Commit walks the whole buffer (CRC-32 and limits,
     80 bytes per sample), which takes milliseconds for a long trajectory; keep it out of the
     1 ms motion task or split it over cycles.
   - The byte order: the CRC-32 is over IEEE-754 binary64 values in little-endian order
     (x86 and ARM controllers store them so); a big-endian controller must swap the bytes.
   - The argument order of StreamWrite: the interface's is Index, Positions, Velocities,
     Crc32; here the scalars (Index, Crc32) are one VAR_INPUT block and the arrays a
     VAR_IN_OUT block, so the server's argument list has to be bound by name.
   - A PLC without streaming leaves out E_StreamState, the Stream* variables, BeginStream /
     StreamWrite / EndStream and the IF eStream <> E_StreamState.Off branches, and maps those
     nodes to "" in the gateway's node map.

   The interface's truth is docs/plc-interface.md and shared/plc_interface.py; the simulated
   PLC (services/plc_sim/model.py, its ring in ring.py and the feed hold in feed_hold.py)
   implements it. tests/test_plc_reference.py checks this file's names, types, states, CASE,
   stream states, refusals and feed-hold formulas against shared/plc_interface.py, the
   documented refusals and services/plc_sim.

   Where the streaming part is simpler than the simulated PLC:
   - The trace of a stream keeps its first TRACE_CAPACITY cycles (the simulated PLC's grows).
   - The refusal texts are shorter (no axis, value or limit); the underrun's and the
     end-of-hold FaultText have the simulated PLC's form.
   - An e-stop during a stream: Fault with StreamState Stopped (the interface names no
     StreamState for it; the simulated PLC has no e-stop).
   - StreamWrite walks its samples (CRC-32, limits: 80 bytes per sample) in the method, like
     Commit; it stores the samples before it advances StreamWriteIndex, so the cyclic body
     never reads a slot that is not written, but a controller whose methods can preempt the
     motion task needs the write index to be updated atomically (a UDINT write is).
   ========================================================================================== *)

(* State (Int32): the numbering of shared/plc_interface.py, PlcState *)
TYPE E_DeltaState :
(
    Idle := 0,          (* no trajectory (power-up, after Abort) *)
    Receiving := 1,     (* BeginUpload accepted; chunks arriving; not startable *)
    Loaded := 2,        (* committed: complete, CRC-verified, within limits; startable *)
    Running := 3,       (* executing; CurrentIndex advances every cycle *)
    Stopping := 4,      (* Stop (or the watchdog): decelerating along the path *)
    Stopped := 5,       (* at rest after a Stop; trajectory still loaded; startable *)
    Done := 6,          (* the last sample was commanded; trajectory still loaded; startable *)
    Fault := 7          (* refused upload / start, watchdog, e-stop; FaultText says why *)
) DINT;
END_TYPE

(* StreamState (Int32): the numbering of shared/plc_interface.py, StreamState *)
TYPE E_StreamState :
(
    Off := 0,           (* no stream: batch mode (or nothing loaded) *)
    Filling := 1,       (* BeginStream accepted; StreamWrite fills the ring; startable when enough *)
    Streaming := 2,     (* running, more samples expected *)
    Ending := 3,        (* running, EndStream marked the final sample *)
    Ended := 4,         (* the final sample was commanded (State Done) *)
    Holding := 5,       (* a feed hold (underrun, refused write, Stop, watchdog) is under way *)
    Underrun := 6,      (* stopped along the path after the ring ran dry before the end (State Fault) *)
    Refused := 7,       (* stopped along the path after a refused StreamWrite (State Fault) *)
    Stopped := 8        (* stopped along the path by Stop (State Stopped) or the watchdog (State Fault) *)
) DINT;
END_TYPE

VAR_GLOBAL CONSTANT
    AXES : UDINT := 5;                          (* A1..A5 *)
    CAPACITY : UDINT := 60000;                  (* samples the buffer holds: 60 s at 1 ms *)
    MAX_CHUNK : UDINT := 2000;                  (* MaxChunkSamples: the client's default chunk *)
    STOP_CYCLES_MAX : UDINT := 200;             (* the longest stop ramp [cycles] *)
    TRACE_CAPACITY : UDINT := 60201;            (* CAPACITY + STOP_CYCLES_MAX + 1 records *)
    CYCLE_S : LREAL := 0.001;                   (* the control cycle [s] *)
    HEARTBEAT_TIMEOUT_S : LREAL := 0.06;        (* WatchdogTimeout [s]: 6 heartbeat periods *)
    STOP_TIME_S : LREAL := 0.2;                 (* Stop: half-cosine ramp of the path speed [s] *)
    WATCHDOG_STOP_TIME_S : LREAL := 0.025;      (* the watchdog's faster ramp [s] *)
    UPLOAD_TIMEOUT_S : LREAL := 30.0;           (* Receiving without a call this long: Fault *)
    START_TOLERANCE : LREAL := 0.05;            (* |actual - sample 0| accepted by Start [machine units] *)
    LIMIT_RTOL : LREAL := 1.0E-9;               (* values exactly at a limit pass *)
    STEP_RTOL : LREAL := 0.02;                  (* second differences at the acceleration limit *)
    (* streaming mode *)
    STREAM_CAPACITY : UDINT := 4000;            (* slots of the ring: 4 s at 1 ms *)
    STREAM_STOP_TIME_S : LREAL := 0.5;          (* the feed hold's ramp of the playback rate [s] *)
    STREAM_LOW_WATER : UDINT := 251;            (* ceil(STREAM_STOP_TIME_S / (2 CYCLE_S)) + 1: the
                                                   samples the feed hold covers, and the one after
                                                   for the Hermite curve *)
    (* OPC UA status codes (OPC 10000-6, Annex A; StatusCode.csv) *)
    UA_GOOD : UDINT := 16#00000000;
    UA_BAD_INVALID_STATE : UDINT := 16#80AF0000;        (* BadInvalidState *)
    UA_BAD_INVALID_ARGUMENT : UDINT := 16#80AB0000;     (* BadInvalidArgument *)
    UA_BAD_OUT_OF_RANGE : UDINT := 16#803C0000;         (* BadOutOfRange *)
    UA_BAD_DATA_LOST : UDINT := 16#809D0000;            (* BadDataLost *)
END_VAR

FUNCTION_BLOCK FB_DeltaplanInterface
VAR_INPUT
    DrivesEnabled : BOOL;                       (* all five drives enabled, referenced, no drive fault *)
    EStopActive : BOOL;                         (* the safety circuit is open (e-stop, guard door) *)
    FaultReset : BOOL;                          (* the operator's fault reset; acts on its rising edge *)
    ActualPositionsIn : ARRAY[0..4] OF LREAL;   (* from the drives [machine units] *)
    ActualVelocitiesIn : ARRAY[0..4] OF LREAL;  (* from the drives [machine units/s] *)
END_VAR
VAR_OUTPUT
    SetPositions : ARRAY[0..4] OF LREAL;        (* position setpoints of this cycle [machine units] *)
    SetVelocities : ARRAY[0..4] OF LREAL;       (* velocity feed-forward of this cycle [machine units/s] *)
END_VAR
VAR
    (* ---- the interface's variables (OPC UA, browse names as in docs/plc-interface.md) ---- *)
    InterfaceVersion : STRING(7) := '1.2';
    State : DINT := 0;                          (* E_DeltaState as Int32; set only by Enter() *)
    FaultText : STRING(255);
    LastError : STRING(255);
    Cycle : LREAL := CYCLE_S;
    SampleCount : UDINT;
    UploadedCount : UDINT;
    CurrentIndex : UDINT;
    TraceCount : UDINT;
    ActualPositions : ARRAY[0..4] OF LREAL;
    ActualVelocities : ARRAY[0..4] OF LREAL;
    MaxChunkSamples : UDINT := MAX_CHUNK;
    Capacity : UDINT := CAPACITY;
    (* the RL5-1450's machine box (shared.plc_interface.machine_limits; the values of
       docs/deltaplan.NodeSet2.xml), rounded inwards *)
    PositionMin : ARRAY[0..4] OF LREAL := [-3151.267, -3151.267, -3151.267, -10119.6, -2115.0];
    PositionMax : ARRAY[0..4] OF LREAL := [3781.521, 3781.521, 3781.521, 10119.6, 2115.0];
    VelocityMax : ARRAY[0..4] OF LREAL := [9453.803, 9453.803, 9453.803, 8052.921, 4469.070];
    Heartbeat : UDINT;                          (* the one variable clients write *)
    WatchdogTimeout : LREAL := HEARTBEAT_TIMEOUT_S;
    MovesToStart : BOOL := FALSE;               (* this skeleton does no move-to-start *)
    (* the streaming mode's (all read-only for clients) *)
    StreamState : DINT := 0;                    (* E_StreamState as Int32; set only by EnterStream() *)
    StreamCapacity : UDINT := STREAM_CAPACITY;
    StreamLowWater : UDINT := STREAM_LOW_WATER;
    StreamWriteIndex : UDINT;                   (* samples written since BeginStream: the next Index *)
    StreamReadIndex : UDINT;                    (* the stream's sample being commanded *)
    StreamEndIndex : UDINT;                     (* FinalCount of EndStream; 0 = not ended *)
    StreamStopTime : LREAL := STREAM_STOP_TIME_S;

    (* ---- internal ---- *)
    eState : E_DeltaState := E_DeltaState.Idle;
    AccelerationMax : ARRAY[0..4] OF LREAL := [63025.357, 63025.357, 63025.357, 48317.530, 27931.692];
    aPos : ARRAY[0..CAPACITY - 1, 0..4] OF LREAL;       (* the buffer: positions[k, j] *)
    aVel : ARRAY[0..CAPACITY - 1, 0..4] OF LREAL;       (* velocities[k, j] *)
    aWritten : ARRAY[0..CAPACITY - 1] OF BOOL;          (* sample k written since BeginUpload *)
    bLoaded : BOOL;                                     (* the buffer passed Commit *)
    aTracePos : ARRAY[0..TRACE_CAPACITY - 1, 0..4] OF LREAL;
    aTraceVel : ARRAY[0..TRACE_CAPACITY - 1, 0..4] OF LREAL;
    aHold : ARRAY[0..4] OF LREAL;                       (* the reference held at rest *)
    bHoldValid : BOOL;
    nActivityCycles : UDINT;                            (* cycles since the last upload call *)
    (* watchdog *)
    nLastHeartbeat : UDINT;
    nBeatAgeCycles : UDINT := 16#FFFFFFFF;              (* cycles since the last new Heartbeat *)
    bWatchdogArmed : BOOL;
    (* execution *)
    nK : UDINT;                                         (* cycles since Start *)
    bStartCycle : BOOL;                                 (* the first cycle of a run: sample 0 *)
    fUStop : LREAL;                                     (* path index where the stop began *)
    fU : LREAL;                                         (* path index during the stop *)
    fStopT : LREAL;                                     (* ramp duration [s] *)
    nStopCycle : UDINT;
    nStopCycles : UDINT;
    sStopReason : STRING(255);                          (* '' = Stop; else the reason: Fault at the end *)
    eHoldEnd : E_StreamState;                           (* the StreamState a stream's stop with a reason ends in *)
    (* streaming: sample i of the stream lives in slot i MOD StreamCapacity (RingSlot) *)
    eStream : E_StreamState := E_StreamState.Off;
    aRingPos : ARRAY[0..STREAM_CAPACITY - 1, 0..4] OF LREAL;
    aRingVel : ARRAY[0..STREAM_CAPACITY - 1, 0..4] OF LREAL;
    fX, fRate, fDU : LREAL;                             (* the feed hold: ramp time / T, playback rate, path advance *)
    rtFaultReset : R_TRIG;
    (* CRC-32 (ISO-HDLC, zlib) *)
    aCrcTable : ARRAY[0..255] OF DWORD;
    bCrcTableReady : BOOL;
    j : UDINT;
END_VAR

(* ------------------------------------------------------------------------------------------
   Methods called by the gateway (OPC UA methods of the DeltaRobot object)
   ------------------------------------------------------------------------------------------ *)

{attribute 'TcRpcEnable' := '1'}
METHOD BeginUpload : UDINT
VAR_INPUT
    SampleCount : UDINT;        (* samples N of the trajectory *)
    Cycle : LREAL;              (* sample spacing [s]; must equal the PLC cycle *)
END_VAR
VAR
    k : UDINT;
END_VAR
    IF eState = E_DeltaState.Running OR eState = E_DeltaState.Stopping THEN
        BeginUpload := Refuse(UA_BAD_INVALID_STATE, 'BeginUpload: the robot is moving', FALSE);
        RETURN;
    END_IF
    (* from any other state: the old buffer is invalid, a Fault is cleared *)
    FaultText := '';
    bLoaded := FALSE;
    THIS^.SampleCount := 0;
    UploadedCount := 0;
    nActivityCycles := 0;
    EnterStream(E_StreamState.Off);             (* batch mode: a stream is discarded *)
    Enter(E_DeltaState.Receiving);
    IF SampleCount < 1 THEN
        BeginUpload := Refuse(UA_BAD_INVALID_ARGUMENT, 'BeginUpload: sample count must be at least 1', TRUE);
        RETURN;
    END_IF
    IF SampleCount > Capacity THEN
        BeginUpload := Refuse(UA_BAD_OUT_OF_RANGE, CONCAT('BeginUpload: samples exceed the capacity of ',
                                                          UDINT_TO_STRING(Capacity)), TRUE);
        RETURN;
    END_IF
    IF ABS(Cycle - THIS^.Cycle) > 1.0E-9 * THIS^.Cycle THEN
        BeginUpload := Refuse(UA_BAD_INVALID_ARGUMENT, 'BeginUpload: cycle does not match the PLC cycle', TRUE);
        RETURN;
    END_IF
    FOR k := 0 TO SampleCount - 1 DO
        aWritten[k] := FALSE;
    END_FOR
    THIS^.SampleCount := SampleCount;
    BeginUpload := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD WriteChunk : UDINT
VAR_INPUT
    Offset : UDINT;             (* index of the first sample of the chunk *)
END_VAR
VAR_IN_OUT
    Positions : ARRAY[*] OF LREAL;      (* 5 * count machine positions, sample-major *)
    Velocities : ARRAY[*] OF LREAL;     (* 5 * count machine velocities, sample-major *)
END_VAR
VAR
    nValues, nCount, i, k, a : DINT;
    lo, lo2 : DINT;
END_VAR
    IF eState <> E_DeltaState.Receiving THEN
        WriteChunk := Refuse(UA_BAD_INVALID_STATE, 'WriteChunk: no upload in progress', FALSE);
        RETURN;
    END_IF
    nActivityCycles := 0;
    lo := LOWER_BOUND(Positions, 1);
    lo2 := LOWER_BOUND(Velocities, 1);
    nValues := UPPER_BOUND(Positions, 1) - lo + 1;
    (* every refusal below faults the upload: a bad chunk is never partly stored *)
    IF nValues <> UPPER_BOUND(Velocities, 1) - lo2 + 1 OR nValues <= 0 OR (nValues MOD 5) <> 0 THEN
        WriteChunk := Refuse(UA_BAD_INVALID_ARGUMENT,
                             'WriteChunk: positions and velocities are not the same non-zero multiple of 5', TRUE);
        RETURN;
    END_IF
    nCount := nValues / 5;
    IF UDINT_TO_DINT(MaxChunkSamples) < nCount THEN
        WriteChunk := Refuse(UA_BAD_INVALID_ARGUMENT, 'WriteChunk: chunk exceeds MaxChunkSamples', TRUE);
        RETURN;
    END_IF
    IF UDINT_TO_DINT(Offset) + nCount > UDINT_TO_DINT(SampleCount) THEN
        WriteChunk := Refuse(UA_BAD_OUT_OF_RANGE, 'WriteChunk: samples outside 0..SampleCount-1', TRUE);
        RETURN;
    END_IF
    FOR i := 0 TO nValues - 1 DO
        IF NOT IsFinite(Positions[lo + i]) OR NOT IsFinite(Velocities[lo2 + i]) THEN
            WriteChunk := Refuse(UA_BAD_INVALID_ARGUMENT,
                                 CONCAT('WriteChunk: a value is not finite at sample ',
                                        DINT_TO_STRING(UDINT_TO_DINT(Offset) + i / 5)), TRUE);
            RETURN;
        END_IF
    END_FOR
    (* store; chunks may come in any order and be repeated: count distinct samples *)
    FOR k := 0 TO nCount - 1 DO
        FOR a := 0 TO 4 DO
            aPos[UDINT_TO_DINT(Offset) + k, a] := Positions[lo + 5 * k + a];
            aVel[UDINT_TO_DINT(Offset) + k, a] := Velocities[lo2 + 5 * k + a];
        END_FOR
        IF NOT aWritten[UDINT_TO_DINT(Offset) + k] THEN
            aWritten[UDINT_TO_DINT(Offset) + k] := TRUE;
            UploadedCount := UploadedCount + 1;
        END_IF
    END_FOR
    WriteChunk := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD Commit : UDINT
VAR_INPUT
    Crc32 : UDINT;              (* CRC-32 of the whole trajectory (positions, then velocities) *)
END_VAR
VAR
    k, a : UDINT;
    crc : DWORD;
    p1, p2 : LREAL;                     (* positions of samples k-1 and k-2 *)
    sProblem : STRING(255);
END_VAR
    IF eState <> E_DeltaState.Receiving THEN
        Commit := Refuse(UA_BAD_INVALID_STATE, 'Commit: no upload in progress', FALSE);
        RETURN;
    END_IF
    (* 1. complete *)
    IF UploadedCount <> SampleCount THEN
        Commit := Refuse(UA_BAD_INVALID_STATE, CONCAT('Commit: incomplete upload, samples written: ',
                                                      UDINT_TO_STRING(UploadedCount)), TRUE);
        RETURN;
    END_IF
    (* 2. CRC-32 over the PLC's own buffer: all positions sample-major, then all velocities;
          zlib.crc32(vel, zlib.crc32(pos)) = one CRC over the concatenation *)
    crc := 16#FFFFFFFF;
    FOR k := 0 TO SampleCount - 1 DO
        FOR a := 0 TO 4 DO
            crc := CrcAddLreal(crc, aPos[k, a]);
        END_FOR
    END_FOR
    FOR k := 0 TO SampleCount - 1 DO
        FOR a := 0 TO 4 DO
            crc := CrcAddLreal(crc, aVel[k, a]);
        END_FOR
    END_FOR
    crc := crc XOR 16#FFFFFFFF;
    IF DWORD_TO_UDINT(crc) <> Crc32 THEN
        Commit := Refuse(UA_BAD_DATA_LOST, 'Commit: CRC-32 mismatch', TRUE);
        RETURN;
    END_IF
    (* 3. machine limits, and the drive's step checks on consecutive setpoints *)
    FOR k := 0 TO SampleCount - 1 DO
        FOR a := 0 TO 4 DO
            IF k >= 1 THEN
                p1 := aPos[k - 1, a];
            END_IF
            IF k >= 2 THEN
                p2 := aPos[k - 2, a];
            END_IF
            sProblem := SampleViolation(k, a, aPos[k, a], aVel[k, a], p1, p2);
            IF sProblem <> '' THEN
                Commit := Refuse(UA_BAD_OUT_OF_RANGE, CONCAT('Commit: ', sProblem), TRUE);
                RETURN;
            END_IF
        END_FOR
    END_FOR
    bLoaded := TRUE;
    Enter(E_DeltaState.Loaded);
    Commit := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD Start : UDINT
VAR
    a : UDINT;
    bStreamStart : BOOL;        (* the start of a stream (StreamState Filling), not of a batch *)
    fFirst : LREAL;             (* sample 0, axis a *)
END_VAR
    IF eState = E_DeltaState.Running OR eState = E_DeltaState.Stopping THEN
        Start := Refuse(UA_BAD_INVALID_STATE, 'Start: already moving', FALSE);
        RETURN;
    END_IF
    bStreamStart := eState = E_DeltaState.Receiving AND eStream = E_StreamState.Filling;
    IF bStreamStart THEN
        (* a stream starts on more than StreamLowWater + 1 samples (the first, and the
           low-water mark after it), or on fewer once EndStream came; else refused without
           Fault: the client writes more and starts again *)
        IF StreamWriteIndex = 0 OR (StreamEndIndex = 0 AND StreamWriteIndex <= StreamLowWater + 1) THEN
            Start := Refuse(UA_BAD_INVALID_STATE,
                            CONCAT(CONCAT('Start: the stream holds ', UDINT_TO_STRING(StreamWriteIndex)),
                                   ' samples; it needs more than StreamLowWater + 1 or EndStream'), FALSE);
            RETURN;
        END_IF
    ELSE
        IF eState = E_DeltaState.Fault THEN
            Start := Refuse(UA_BAD_INVALID_STATE, CONCAT('Start: PLC in Fault: ', FaultText), FALSE);
            RETURN;
        END_IF
        (* a stream that ran (Done, Stopped) is not startable again: bLoaded is FALSE *)
        IF NOT bLoaded OR NOT (eState = E_DeltaState.Loaded OR eState = E_DeltaState.Stopped
                               OR eState = E_DeltaState.Done) THEN
            Start := Refuse(UA_BAD_INVALID_STATE, 'Start: no trajectory loaded', TRUE);
            RETURN;
        END_IF
    END_IF
    (* not ready to move: refused without Fault, the trajectory stays loaded *)
    IF EStopActive OR NOT DrivesEnabled THEN
        Start := Refuse(UA_BAD_INVALID_STATE, 'Start: drives not enabled or e-stop active', FALSE);
        RETURN;
    END_IF
    (* MovesToStart = FALSE: the gateway checked that sample 0 is where the robot is; check
       again here, the robot may have been moved by hand since (for a stream: its sample 0) *)
    FOR a := 0 TO 4 DO
        IF bStreamStart THEN
            fFirst := aRingPos[RingSlot(0), a];
        ELSE
            fFirst := aPos[0, a];
        END_IF
        IF ABS(ActualPositions[a] - fFirst) > START_TOLERANCE THEN
            Start := Refuse(UA_BAD_INVALID_STATE, 'Start: the robot is not at the first sample', TRUE);
            RETURN;
        END_IF
    END_FOR
    (* the watchdog is armed when a heartbeat came at most WatchdogTimeout before Start *)
    bWatchdogArmed := WatchdogTimeout > 0.0 AND UDINT_TO_LREAL(nBeatAgeCycles) * Cycle <= WatchdogTimeout;
    nK := 0;
    bStartCycle := TRUE;
    CurrentIndex := 0;
    TraceCount := 0;
    IF bStreamStart THEN
        StreamReadIndex := 0;
        IF StreamEndIndex = 0 THEN
            EnterStream(E_StreamState.Streaming);
        ELSE
            EnterStream(E_StreamState.Ending);
        END_IF
    END_IF
    Enter(E_DeltaState.Running);
    Start := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD Stop : UDINT
    (* a controlled stop along the path; a no-op in any state but Running. A stream's is
       the feed hold (StreamStopTime), then Stopped, StreamState Stopped *)
    IF eState = E_DeltaState.Running AND eStream <> E_StreamState.Off THEN
        BeginStop(StreamStopTime, '', E_StreamState.Stopped);
    ELSIF eState = E_DeltaState.Running THEN
        BeginStop(STOP_TIME_S, '', E_StreamState.Stopped);
    END_IF
    Stop := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD Abort : UDINT
    (* immediate: the reference freezes at the last commanded sample (the drives hold there),
       the trajectory is discarded, a Fault is cleared; the trace stays readable *)
    aHold := SetPositions;
    bHoldValid := TRUE;
    bLoaded := FALSE;
    SampleCount := 0;
    UploadedCount := 0;
    FaultText := '';
    bWatchdogArmed := FALSE;
    EnterStream(E_StreamState.Off);             (* a stream is discarded too *)
    Enter(E_DeltaState.Idle);
    Abort := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD BeginStream : UDINT
VAR_INPUT
    Cycle : LREAL;              (* sample spacing [s]; must equal the PLC cycle *)
END_VAR
    IF eState = E_DeltaState.Running OR eState = E_DeltaState.Stopping THEN
        BeginStream := Refuse(UA_BAD_INVALID_STATE, 'BeginStream: the robot is moving', FALSE);
        RETURN;
    END_IF
    (* from any other state: any trajectory (batch or stream) is discarded, a Fault cleared;
       an empty ring at write index 0 *)
    FaultText := '';
    bLoaded := FALSE;
    SampleCount := 0;
    UploadedCount := 0;
    nActivityCycles := 0;
    EnterStream(E_StreamState.Filling);
    Enter(E_DeltaState.Receiving);
    IF ABS(Cycle - THIS^.Cycle) > 1.0E-9 * THIS^.Cycle THEN
        BeginStream := Refuse(UA_BAD_INVALID_ARGUMENT, 'BeginStream: cycle does not match the PLC cycle', TRUE);
        RETURN;
    END_IF
    BeginStream := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD StreamWrite : UDINT
VAR_INPUT
    Index : UDINT;              (* absolute index of the first sample: must equal StreamWriteIndex *)
    Crc32 : UDINT;              (* CRC-32 of these samples only (positions, then velocities) *)
END_VAR
VAR_IN_OUT
    Positions : ARRAY[*] OF LREAL;      (* 5 * count machine positions, sample-major *)
    Velocities : ARRAY[*] OF LREAL;     (* 5 * count machine velocities, sample-major *)
END_VAR
VAR
    nValues, nCount, i, k, a, lo, lo2 : DINT;
    nRead, nSample : UDINT;
    crc : DWORD;
    p1, p2 : LREAL;                     (* positions of samples nSample-1 and nSample-2 *)
    sProblem : STRING(255);
END_VAR
    (* 1. a stream that takes samples: Filling or Streaming, not ended. Else (Holding, after
          EndStream, batch mode, Fault) refused without Fault *)
    IF NOT (eStream = E_StreamState.Filling OR eStream = E_StreamState.Streaming) OR StreamEndIndex > 0 THEN
        StreamWrite := Refuse(UA_BAD_INVALID_STATE, 'StreamWrite: no stream takes samples', FALSE);
        RETURN;
    END_IF
    nActivityCycles := 0;
    lo := LOWER_BOUND(Positions, 1);
    lo2 := LOWER_BOUND(Velocities, 1);
    nValues := UPPER_BOUND(Positions, 1) - lo + 1;
    (* 2. malformed: refused into Fault (while running: the feed hold, then Fault) *)
    IF nValues <> UPPER_BOUND(Velocities, 1) - lo2 + 1 OR nValues <= 0 OR (nValues MOD 5) <> 0 THEN
        StreamWrite := RefuseStream(UA_BAD_INVALID_ARGUMENT,
                                    'StreamWrite: positions and velocities are not the same non-zero multiple of 5');
        RETURN;
    END_IF
    nCount := nValues / 5;
    IF UDINT_TO_DINT(MaxChunkSamples) < nCount THEN
        StreamWrite := RefuseStream(UA_BAD_INVALID_ARGUMENT, 'StreamWrite: write exceeds MaxChunkSamples');
        RETURN;
    END_IF
    (* 3. the write index and the room: refused without Fault; the client reads
          StreamWriteIndex / StreamReadIndex and goes on (after a lost reply too) *)
    IF Index <> StreamWriteIndex THEN
        StreamWrite := Refuse(UA_BAD_OUT_OF_RANGE,
                              CONCAT(CONCAT(CONCAT('StreamWrite: Index ', UDINT_TO_STRING(Index)),
                                            ' is not the write index '), UDINT_TO_STRING(StreamWriteIndex)), FALSE);
        RETURN;
    END_IF
    (* a slot is free again once the read index has passed its sample: a write fits when
       StreamWriteIndex + count - StreamReadIndex <= StreamCapacity (read index 0 before Start) *)
    IF eState = E_DeltaState.Running THEN
        nRead := StreamReadIndex;
    ELSE
        nRead := 0;
    END_IF
    IF UDINT_TO_DINT(StreamWriteIndex - nRead) + nCount > UDINT_TO_DINT(StreamCapacity) THEN
        StreamWrite := Refuse(UA_BAD_OUT_OF_RANGE,
                              CONCAT(CONCAT('StreamWrite: the ring is full: ',
                                            UDINT_TO_STRING(StreamCapacity - (StreamWriteIndex - nRead))),
                                     ' free'), FALSE);
        RETURN;
    END_IF
    (* 4. the values: finite, the CRC-32 of these samples, the checks at Commit on the new
          samples with the last two written in front; each refused into Fault (while running:
          the feed hold, then Fault) *)
    FOR i := 0 TO nValues - 1 DO
        IF NOT IsFinite(Positions[lo + i]) OR NOT IsFinite(Velocities[lo2 + i]) THEN
            StreamWrite := RefuseStream(UA_BAD_INVALID_ARGUMENT,
                                        CONCAT('StreamWrite: a value is not finite at sample ',
                                               DINT_TO_STRING(UDINT_TO_DINT(Index) + i / 5)));
            RETURN;
        END_IF
    END_FOR
    crc := 16#FFFFFFFF;
    FOR i := 0 TO nValues - 1 DO
        crc := CrcAddLreal(crc, Positions[lo + i]);
    END_FOR
    FOR i := 0 TO nValues - 1 DO
        crc := CrcAddLreal(crc, Velocities[lo2 + i]);
    END_FOR
    crc := crc XOR 16#FFFFFFFF;
    IF DWORD_TO_UDINT(crc) <> Crc32 THEN
        StreamWrite := RefuseStream(UA_BAD_DATA_LOST,
                                    CONCAT('StreamWrite: CRC-32 mismatch at index ', UDINT_TO_STRING(Index)));
        RETURN;
    END_IF
    FOR k := 0 TO nCount - 1 DO
        nSample := Index + DINT_TO_UDINT(k);
        FOR a := 0 TO 4 DO
            (* the samples in front: of this write, or the ring's last two (not yet overwritten:
               nothing is stored before every check has passed) *)
            IF k >= 1 THEN
                p1 := Positions[lo + 5 * (k - 1) + a];
            ELSIF nSample >= 1 THEN
                p1 := aRingPos[RingSlot(nSample - 1), a];
            END_IF
            IF k >= 2 THEN
                p2 := Positions[lo + 5 * (k - 2) + a];
            ELSIF nSample >= 2 THEN
                p2 := aRingPos[RingSlot(nSample - 2), a];
            END_IF
            sProblem := SampleViolation(nSample, DINT_TO_UDINT(a), Positions[lo + 5 * k + a],
                                        Velocities[lo2 + 5 * k + a], p1, p2);
            IF sProblem <> '' THEN
                StreamWrite := RefuseStream(UA_BAD_OUT_OF_RANGE, CONCAT('StreamWrite: ', sProblem));
                RETURN;
            END_IF
        END_FOR
    END_FOR
    (* 5. store: sample i in slot i MOD StreamCapacity; the write index last, so the cyclic
          body never sees an index ahead of its samples *)
    FOR k := 0 TO nCount - 1 DO
        FOR a := 0 TO 4 DO
            aRingPos[RingSlot(Index + DINT_TO_UDINT(k)), a] := Positions[lo + 5 * k + a];
            aRingVel[RingSlot(Index + DINT_TO_UDINT(k)), a] := Velocities[lo2 + 5 * k + a];
        END_FOR
    END_FOR
    StreamWriteIndex := StreamWriteIndex + DINT_TO_UDINT(nCount);
    SampleCount := StreamWriteIndex;            (* a batch-only supervisor sees the progress *)
    UploadedCount := StreamWriteIndex;
    StreamWrite := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD EndStream : UDINT
VAR_INPUT
    FinalCount : UDINT;         (* samples of the whole stream: must equal StreamWriteIndex *)
END_VAR
    IF NOT (eStream = E_StreamState.Filling OR eStream = E_StreamState.Streaming) OR StreamEndIndex > 0 THEN
        EndStream := Refuse(UA_BAD_INVALID_STATE, 'EndStream: no stream to end', FALSE);
        RETURN;
    END_IF
    IF FinalCount <> StreamWriteIndex OR FinalCount < 1 THEN
        EndStream := Refuse(UA_BAD_OUT_OF_RANGE, 'EndStream: FinalCount is not the samples written', FALSE);
        RETURN;
    END_IF
    (* the PLC runs to sample FinalCount - 1, then Done; no underrun after this *)
    StreamEndIndex := FinalCount;
    IF eState = E_DeltaState.Running THEN
        EnterStream(E_StreamState.Ending);
    END_IF
    EndStream := UA_GOOD;
END_METHOD

{attribute 'TcRpcEnable' := '1'}
METHOD ReadTrace : UDINT
VAR_INPUT
    Offset : UDINT;             (* first recorded cycle *)
    Count : UDINT;              (* cycles to read (at most MaxChunkSamples) *)
END_VAR
VAR_IN_OUT
    (* the call's output arguments, filled with 5 * n values, sample-major *)
    Positions : ARRAY[*] OF LREAL;
    Velocities : ARRAY[*] OF LREAL;
END_VAR
VAR
    n, k, a : UDINT;
END_VAR
    IF Count > MaxChunkSamples THEN
        ReadTrace := Refuse(UA_BAD_INVALID_ARGUMENT, 'ReadTrace: Count exceeds MaxChunkSamples', FALSE);
        RETURN;
    END_IF
    IF Offset > TraceCount THEN
        ReadTrace := Refuse(UA_BAD_OUT_OF_RANGE, 'ReadTrace: Offset beyond the recorded cycles', FALSE);
        RETURN;
    END_IF
    n := MIN(Count, TraceCount - Offset);       (* clipped to what was recorded *)
    IF n > 0 THEN                               (* UDINT: n - 1 must not wrap around *)
        FOR k := 0 TO n - 1 DO
            FOR a := 0 TO 4 DO
                Positions[LOWER_BOUND(Positions, 1) + 5 * k + a] := aTracePos[Offset + k, a];
                Velocities[LOWER_BOUND(Velocities, 1) + 5 * k + a] := aTraceVel[Offset + k, a];
            END_FOR
        END_FOR
    END_IF
    ReadTrace := UA_GOOD;
END_METHOD

(* ------------------------------------------------------------------------------------------
   Private helpers
   ------------------------------------------------------------------------------------------ *)

METHOD PRIVATE Enter
VAR_INPUT
    eNew : E_DeltaState;
END_VAR
    (* the one place the state changes: the OPC UA variable follows *)
    eState := eNew;
    State := TO_DINT(eNew);
END_METHOD

METHOD PRIVATE EnterStream
VAR_INPUT
    eNew : E_StreamState;
END_VAR
    (* the one place the stream state changes: the OPC UA variable follows. Off (batch mode,
       no ring) and Filling (an empty ring) start the indices at 0 *)
    eStream := eNew;
    StreamState := TO_DINT(eNew);
    IF eNew = E_StreamState.Off OR eNew = E_StreamState.Filling THEN
        StreamWriteIndex := 0;
        StreamReadIndex := 0;
        StreamEndIndex := 0;
    END_IF
END_METHOD

METHOD PRIVATE RingSlot : UDINT
VAR_INPUT
    i : UDINT;                  (* absolute sample index of the stream *)
END_VAR
    RingSlot := i MOD StreamCapacity;
END_METHOD

METHOD PRIVATE Refuse : UDINT
VAR_INPUT
    Status : UDINT;             (* the Bad status code the call answers with *)
    Text : STRING(255);         (* one line: what was refused and why *)
    ToFault : BOOL;             (* TRUE: the refusal faults (see the States table) *)
END_VAR
    LastError := Text;
    IF ToFault THEN
        FaultText := Text;
        bLoaded := FALSE;
        IF eStream <> E_StreamState.Off THEN
            (* a stream refused into Fault (a stop along the path sets its own after this) *)
            EnterStream(E_StreamState.Refused);
        END_IF
        Enter(E_DeltaState.Fault);
    END_IF
    Refuse := Status;
END_METHOD

METHOD PRIVATE RefuseStream : UDINT
VAR_INPUT
    Status : UDINT;             (* the Bad status code the call answers with *)
    Text : STRING(255);         (* one line: what was refused and why *)
END_VAR
    (* a bad StreamWrite: before Start, Fault at once; while running, the feed hold along the
       buffered path first, then Fault with StreamState Refused (FaultText: Text and where it
       stopped). The call answers Status either way. *)
    IF eState = E_DeltaState.Running THEN
        LastError := Text;
        BeginStop(StreamStopTime, Text, E_StreamState.Refused);
        RefuseStream := Status;
    ELSE
        RefuseStream := Refuse(Status, Text, TRUE);
    END_IF
END_METHOD

METHOD PRIVATE CeilCount : UDINT
VAR_INPUT
    x : LREAL;                  (* >= 0 *)
END_VAR
    (* ceil(x), a count; x a hair above an integer (rounding of T / Cycle) counts as that integer *)
    CeilCount := DINT_TO_UDINT(TRUNC(x - 1.0E-9));
    IF UDINT_TO_LREAL(CeilCount) < x - 1.0E-9 THEN
        CeilCount := CeilCount + 1;
    END_IF
END_METHOD

METHOD PRIVATE IsFinite : BOOL
VAR_INPUT
    x : LREAL;
END_VAR
    (* NaN <> NaN; an infinity minus itself is NaN *)
    IsFinite := (x = x) AND ((x - x) = 0.0);
END_METHOD

METHOD PRIVATE SampleViolation : STRING(255)
VAR_INPUT
    k : UDINT;                  (* absolute index of the sample *)
    a : UDINT;                  (* axis 0..4 = A1..A5 *)
    p : LREAL;                  (* its position [machine units] *)
    v : LREAL;                  (* its velocity [machine units/s] *)
    p1 : LREAL;                 (* the position of sample k-1 (read when k >= 1) *)
    p2 : LREAL;                 (* the position of sample k-2 (read when k >= 2) *)
END_VAR
VAR
    lo, hi, step, acc : LREAL;
END_VAR
    (* the checks at Commit (docs/plc-interface.md, "Checks at Commit"), one sample and axis
       at a time: the machine limits, and the drive's step checks on consecutive setpoints.
       '' = none broken; else the first broken one and the sample it names. Commit and
       StreamWrite both use it: the rule lives here. *)
    SampleViolation := '';
    lo := PositionMin[a] - LIMIT_RTOL * MAX(1.0, ABS(PositionMin[a]));
    hi := PositionMax[a] + LIMIT_RTOL * MAX(1.0, ABS(PositionMax[a]));
    IF p < lo OR p > hi THEN
        SampleViolation := CONCAT('position beyond the limits at sample ', UDINT_TO_STRING(k));
        RETURN;
    END_IF
    IF ABS(v) > VelocityMax[a] * (1.0 + LIMIT_RTOL) THEN
        SampleViolation := CONCAT('velocity beyond the limit at sample ', UDINT_TO_STRING(k));
        RETURN;
    END_IF
    IF k >= 1 THEN
        step := ABS(p - p1) / Cycle;
        IF step > VelocityMax[a] * (1.0 + 1.0E-6) + AccelerationMax[a] * Cycle / 2.0 THEN
            SampleViolation := CONCAT('velocity from consecutive setpoints beyond the limit at sample ',
                                      UDINT_TO_STRING(k));
            RETURN;
        END_IF
    END_IF
    IF k >= 2 THEN
        acc := ABS(p - 2.0 * p1 + p2) / (Cycle * Cycle);
        IF acc > AccelerationMax[a] * (1.0 + STEP_RTOL) THEN
            (* the sample named is the centre of the second difference *)
            SampleViolation := CONCAT('acceleration from consecutive setpoints beyond the limit at sample ',
                                      UDINT_TO_STRING(k - 1));
            RETURN;
        END_IF
    END_IF
END_METHOD

METHOD PRIVATE CrcAddLreal : DWORD
VAR_INPUT
    Crc : DWORD;                (* the running CRC register (not yet final-XORed) *)
    Value : LREAL;
END_VAR
VAR
    pByte : POINTER TO BYTE;
    i, n : UINT;
    c : DWORD;
END_VAR
    IF NOT bCrcTableReady THEN
        (* reflected polynomial 0xEDB88320 (= 0x04C11DB7 bit-reversed) *)
        FOR n := 0 TO 255 DO
            c := UINT_TO_DWORD(n);
            FOR i := 0 TO 7 DO
                IF (c AND 16#00000001) <> 0 THEN
                    c := 16#EDB88320 XOR SHR(c, 1);
                ELSE
                    c := SHR(c, 1);
                END_IF
            END_FOR
            aCrcTable[n] := c;
        END_FOR
        bCrcTableReady := TRUE;
    END_IF
    (* the 8 bytes of the value as stored (little-endian on this controller) *)
    pByte := ADR(Value);
    c := Crc;
    FOR i := 0 TO 7 DO
        c := aCrcTable[DWORD_TO_UINT((c XOR BYTE_TO_DWORD(pByte[i])) AND 16#000000FF)] XOR SHR(c, 8);
    END_FOR
    CrcAddLreal := c;
    (* check: "123456789" gives 0xCBF43926; the trajectory of docs/plc-interface.md "CRC-32"
       (positions [[1,2,3,4,5],[6,7,8,9,10]], velocities [[0.5,-0.5,0,0,0],[0.25,0,0,0,-1]])
       gives 0x08CA383A *)
END_METHOD

METHOD PRIVATE BeginStop
VAR_INPUT
    T : LREAL;                  (* ramp duration [s], > 0 *)
    Reason : STRING(255);       (* '' for Stop; else the reason (watchdog, underrun, refused write): Fault at the end *)
    HoldEnd : E_StreamState;    (* a stream: the StreamState a stop with a Reason ends in *)
END_VAR
    fUStop := UDINT_TO_LREAL(nK);
    fU := fUStop;
    fStopT := T;
    nStopCycle := 0;
    sStopReason := Reason;
    eHoldEnd := HoldEnd;
    IF Reason <> '' THEN
        LastError := Reason;
    END_IF
    IF eStream <> E_StreamState.Off THEN
        (* the feed hold: ceil(T / Cycle) cycles; it covers T / (2 Cycle) samples, which the
           low-water mark keeps in the ring *)
        nStopCycles := CeilCount(T / Cycle);
        EnterStream(E_StreamState.Holding);
    ELSE
        nStopCycles := MIN(LREAL_TO_UDINT(T / Cycle), STOP_CYCLES_MAX);    (* rounded *)
    END_IF
    Enter(E_DeltaState.Stopping);
END_METHOD

METHOD PRIVATE Command
VAR_INPUT
    u : LREAL;                  (* path index: sample u (between samples: interpolated) *)
    Rate : LREAL;               (* path speed 0..1 (scales the velocity feed-forward) *)
END_VAR
VAR
    i0, i1 : UDINT;
    w : LREAL;
    a : UDINT;
END_VAR
    i0 := MIN(DINT_TO_UDINT(TRUNC(u)), SampleCount - 1);
    i1 := MIN(i0 + 1, SampleCount - 1);
    w := u - UDINT_TO_LREAL(i0);
    FOR a := 0 TO 4 DO
        SetPositions[a] := aPos[i0, a] + w * (aPos[i1, a] - aPos[i0, a]);
        SetVelocities[a] := (aVel[i0, a] + w * (aVel[i1, a] - aVel[i0, a])) * Rate;
    END_FOR
END_METHOD

METHOD PRIVATE StreamCommand
VAR_INPUT
    u : LREAL;                  (* path index: sample u of the stream (between samples: interpolated) *)
    Rate : LREAL;               (* playback rate 0..1 *)
END_VAR
VAR
    i0, i1, s0, s1 : UDINT;
    w, w2, w3 : LREAL;
    h00, h10, h01, h11 : LREAL; (* cubic Hermite basis at w *)
    d00, d10, d01, d11 : LREAL; (* its derivative d/dw *)
    m0, m1, dpdu : LREAL;
    a : UDINT;
END_VAR
    (* between samples i0 and i0 + 1 the cubic Hermite curve of their positions and
       velocities (tangents in units per sample: velocity * Cycle): C1 across samples, so the
       feed hold has no kink; at an integer u it is sample u itself. Samples past the last
       written read the last one. *)
    i0 := MIN(DINT_TO_UDINT(TRUNC(u + 1.0E-12)), StreamWriteIndex - 1);
    i1 := MIN(i0 + 1, StreamWriteIndex - 1);
    w := MAX(0.0, MIN(1.0, u - UDINT_TO_LREAL(i0)));
    s0 := RingSlot(i0);
    s1 := RingSlot(i1);
    w2 := w * w;
    w3 := w2 * w;
    h00 := 2.0 * w3 - 3.0 * w2 + 1.0;
    h10 := w3 - 2.0 * w2 + w;
    h01 := -2.0 * w3 + 3.0 * w2;
    h11 := w3 - w2;
    d00 := 6.0 * w2 - 6.0 * w;
    d10 := 3.0 * w2 - 4.0 * w + 1.0;
    d01 := -6.0 * w2 + 6.0 * w;
    d11 := 3.0 * w2 - 2.0 * w;
    FOR a := 0 TO 4 DO
        m0 := aRingVel[s0, a] * Cycle;
        m1 := aRingVel[s1, a] * Cycle;
        SetPositions[a] := h00 * aRingPos[s0, a] + h10 * m0 + h01 * aRingPos[s1, a] + h11 * m1;
        dpdu := d00 * aRingPos[s0, a] + d10 * m0 + d01 * aRingPos[s1, a] + d11 * m1;
        SetVelocities[a] := dpdu * Rate / Cycle;
    END_FOR
END_METHOD

METHOD PRIVATE Record
    (* one trace record per cycle of the run: record 0 is the state at Start *)
    IF TraceCount < TRACE_CAPACITY THEN
        FOR j := 0 TO 4 DO
            aTracePos[TraceCount, j] := ActualPositionsIn[j];
            aTraceVel[TraceCount, j] := ActualVelocitiesIn[j];
        END_FOR
        TraceCount := TraceCount + 1;
    END_IF
END_METHOD

METHOD PRIVATE HoldAll
    (* at rest: hold the last reference (or, after power-up, where the axes are) *)
    IF NOT bHoldValid THEN
        aHold := ActualPositionsIn;
        bHoldValid := TRUE;
    END_IF
    SetPositions := aHold;
    FOR j := 0 TO 4 DO
        SetVelocities[j] := 0.0;
    END_FOR
END_METHOD

(* ------------------------------------------------------------------------------------------
   The cyclic body: called once per control cycle (Cycle = 1 ms) in the motion task
   ------------------------------------------------------------------------------------------ *)

ActualPositions := ActualPositionsIn;
ActualVelocities := ActualVelocitiesIn;
rtFaultReset(CLK := FaultReset);

(* 1. E-stop and drive enable. The safe stop itself is the drives' and the safety controller's
      (STO / SS1); this block only follows: the reference tracks the actual positions so the
      drives do not jump when they are enabled again, and a run under way ends in Fault. *)
IF EStopActive OR NOT DrivesEnabled THEN
    IF eState = E_DeltaState.Running OR eState = E_DeltaState.Stopping THEN
        FaultText := CONCAT('e-stop or drives disabled during the run at sample ', UDINT_TO_STRING(CurrentIndex));
        LastError := FaultText;
        bLoaded := FALSE;
        IF eStream <> E_StreamState.Off THEN
            (* the interface has no StreamState for an e-stop: this skeleton says Stopped, the
               FaultText says why *)
            EnterStream(E_StreamState.Stopped);
        END_IF
        Enter(E_DeltaState.Fault);
    END_IF
    aHold := ActualPositionsIn;
    bHoldValid := TRUE;
END_IF

(* 2. The operator's fault reset acts as Abort once the robot is ready again: Fault -> Idle,
      the trajectory discarded (the gateway uploads it again). *)
IF rtFaultReset.Q AND eState = E_DeltaState.Fault AND DrivesEnabled AND NOT EStopActive THEN
    Abort();
END_IF

(* 3. The heartbeat watchdog: only a new value counts; armed at Start (a beat at most
      WatchdogTimeout old) or by a beat while the robot moves; trips only while Running. *)
IF Heartbeat <> nLastHeartbeat THEN
    nLastHeartbeat := Heartbeat;
    nBeatAgeCycles := 0;
    IF (eState = E_DeltaState.Running OR eState = E_DeltaState.Stopping) AND WatchdogTimeout > 0.0 THEN
        bWatchdogArmed := TRUE;
    END_IF
ELSIF nBeatAgeCycles < 16#FFFFFFFF THEN
    nBeatAgeCycles := nBeatAgeCycles + 1;
END_IF
IF bWatchdogArmed AND eState = E_DeltaState.Running
        AND UDINT_TO_LREAL(nBeatAgeCycles) * Cycle > WatchdogTimeout THEN
    bWatchdogArmed := FALSE;
    (* a stream's watchdog stop is the feed hold over the watchdog's time, then Fault with
       StreamState Stopped *)
    BeginStop(WATCHDOG_STOP_TIME_S, CONCAT('watchdog: no heartbeat for ms: ',
                                           LREAL_TO_STRING(UDINT_TO_LREAL(nBeatAgeCycles) * Cycle * 1000.0)),
              E_StreamState.Stopped);
END_IF

(* 4. The stream's underrun. While running a stream not ended, sample k is commanded only while
      StreamWriteIndex - 1 - k >= StreamLowWater. Sample nK was (with the samples written then),
      so when no sample came since, sample nK + 1 would leave fewer than StreamLowWater ahead:
      the feed hold starts from nK, and this cycle is its first (the Stopping branch below).
      The low-water mark is what the hold covers, T / (2 Cycle) samples, and the one after it
      for the Hermite curve, so the hold never runs out of samples. *)
IF eState = E_DeltaState.Running AND eStream <> E_StreamState.Off AND NOT bStartCycle
        AND StreamEndIndex = 0 AND StreamWriteIndex - 1 - nK <= StreamLowWater THEN
    BeginStop(StreamStopTime,
              CONCAT(CONCAT(CONCAT(CONCAT('stream underrun: ', UDINT_TO_STRING(StreamWriteIndex - 1 - nK)),
                                   CONCAT(' samples ahead at sample ', UDINT_TO_STRING(nK))),
                            CONCAT(' (low-water mark ', UDINT_TO_STRING(StreamLowWater))),
                     CONCAT(CONCAT('), ', UDINT_TO_STRING(StreamWriteIndex)), ' written, no EndStream')),
              E_StreamState.Underrun);
END_IF

(* 5. The state machine *)
CASE eState OF
    E_DeltaState.Idle:
        HoldAll();

    E_DeltaState.Receiving:
        HoldAll();
        nActivityCycles := nActivityCycles + 1;
        IF UDINT_TO_LREAL(nActivityCycles) * Cycle > UPLOAD_TIMEOUT_S THEN
            Refuse(UA_BAD_INVALID_STATE, 'upload timed out: nothing received for 30 s', TRUE);
        END_IF

    E_DeltaState.Loaded, E_DeltaState.Stopped, E_DeltaState.Done:
        HoldAll();

    E_DeltaState.Running:
        (* cycle k after Start commands sample k *)
        IF bStartCycle THEN
            bStartCycle := FALSE;
        ELSE
            nK := nK + 1;
        END_IF
        IF eStream <> E_StreamState.Off THEN
            (* a stream: sample nK from the ring (step 4 made sure it is there: nK <
               StreamWriteIndex - StreamLowWater, or ended and nK < StreamEndIndex) *)
            CurrentIndex := nK;
            StreamReadIndex := nK;
            StreamCommand(UDINT_TO_LREAL(nK), 1.0);
            Record();       (* simplification: a stream's trace keeps its first TRACE_CAPACITY cycles *)
            IF StreamEndIndex > 0 AND nK >= StreamEndIndex - 1 THEN
                aHold := SetPositions;
                bHoldValid := TRUE;
                bWatchdogArmed := FALSE;
                EnterStream(E_StreamState.Ended);
                Enter(E_DeltaState.Done);
            END_IF
        ELSE
            CurrentIndex := MIN(nK, SampleCount - 1);
            Command(UDINT_TO_LREAL(CurrentIndex), 1.0);
            Record();
            IF CurrentIndex >= SampleCount - 1 THEN
                aHold := SetPositions;
                bHoldValid := TRUE;
                bWatchdogArmed := FALSE;
                Enter(E_DeltaState.Done);
            END_IF
        END_IF

    E_DeltaState.Stopping:
        nStopCycle := nStopCycle + 1;
        nK := nK + 1;
        IF eStream <> E_StreamState.Off THEN
            (* the feed hold (services/plc_sim/feed_hold.py): the playback rate ramps 1 -> 0 over
               T = fStopT as the quintic smoothstep, rate = 1 - (10 x^3 - 15 x^4 + 6 x^5) with
               x = t / T (slope and curvature zero at both ends); the path index advances by its
               integral, T (x - 2.5 x^4 + 3 x^5 - x^6) / Cycle samples (T / (2 Cycle) at the end),
               and stops at the last sample written; between samples the cubic Hermite curve *)
            fX := MIN(UDINT_TO_LREAL(nStopCycle) * Cycle, fStopT) / fStopT;
            fRate := 1.0 - fX * fX * fX * (10.0 - 15.0 * fX + 6.0 * fX * fX);
            fDU := fStopT * (fX - fX * fX * fX * fX * (2.5 - 3.0 * fX + fX * fX)) / Cycle;
            fU := MIN(fUStop + fDU, UDINT_TO_LREAL(StreamWriteIndex - 1));
            StreamCommand(fU, fRate);
            CurrentIndex := MIN(DINT_TO_UDINT(TRUNC(fU + 1.0E-9)), StreamWriteIndex - 1);
            StreamReadIndex := CurrentIndex;
            Record();
            IF StreamEndIndex > 0 AND fU >= UDINT_TO_LREAL(StreamWriteIndex - 1) THEN
                (* an ended stream whose last sample comes within the hold: Done *)
                aHold := SetPositions;
                bHoldValid := TRUE;
                bWatchdogArmed := FALSE;
                EnterStream(E_StreamState.Ended);
                Enter(E_DeltaState.Done);
            ELSIF nStopCycle >= nStopCycles THEN
                (* at rest on the path; a ring cannot start again from its sample 0 *)
                aHold := SetPositions;
                bHoldValid := TRUE;
                bWatchdogArmed := FALSE;
                bLoaded := FALSE;
                IF sStopReason = '' THEN
                    EnterStream(E_StreamState.Stopped);
                    Enter(E_DeltaState.Stopped);
                ELSE
                    (* underrun, refused write, watchdog: Fault, then the StreamState the hold
                       ends in (after Refuse, which says Refused) *)
                    Refuse(UA_BAD_INVALID_STATE,
                           CONCAT(CONCAT(sStopReason, '; stopped along the path at sample '),
                                  UDINT_TO_STRING(CurrentIndex)), TRUE);
                    EnterStream(eHoldEnd);
                END_IF
            END_IF
        ELSE
            (* path speed 0.5 (1 + cos(pi t / T)) from 1 to 0 over T; the path index is its integral *)
            fU := fUStop + (0.5 * MIN(UDINT_TO_LREAL(nStopCycle) * Cycle, fStopT)
                            + fStopT / (2.0 * 3.141592653589793)
                              * SIN(3.141592653589793 * MIN(UDINT_TO_LREAL(nStopCycle) * Cycle, fStopT) / fStopT)) / Cycle;
            IF fU >= UDINT_TO_LREAL(SampleCount - 1) THEN
                (* the path ends first: Done *)
                CurrentIndex := SampleCount - 1;
                Command(UDINT_TO_LREAL(CurrentIndex), 0.0);
                Record();
                aHold := SetPositions;
                bHoldValid := TRUE;
                bWatchdogArmed := FALSE;
                Enter(E_DeltaState.Done);
            ELSE
                CurrentIndex := DINT_TO_UDINT(TRUNC(fU));
                Command(fU, 0.5 * (1.0 + COS(3.141592653589793 * MIN(UDINT_TO_LREAL(nStopCycle) * Cycle, fStopT) / fStopT)));
                Record();
                IF nStopCycle >= nStopCycles THEN
                    aHold := SetPositions;
                    bHoldValid := TRUE;
                    bWatchdogArmed := FALSE;
                    IF sStopReason = '' THEN
                        Enter(E_DeltaState.Stopped);
                    ELSE
                        (* the watchdog's stop ends in Fault; the trajectory is no longer startable *)
                        Refuse(UA_BAD_INVALID_STATE, CONCAT(sStopReason, '; stopped along the path'), TRUE);
                    END_IF
                END_IF
            END_IF
        END_IF

    E_DeltaState.Fault:
        HoldAll();
END_CASE

END_FUNCTION_BLOCK
