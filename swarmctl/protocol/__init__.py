"""The protocol vocabulary: everything that crosses a process boundary, named once.

* `mavlink`    MAVLink numbers we put on the wire: components, system ids, type masks, frames, results
* `ardupilot`  what we rely on from ArduPilot Copter: mode numbers, failsafe actions, parameters
* `sensor`     how the signal sensor is reported (NAMED_VALUE_FLOAT "SIG<k>", NAMED_VALUE_INT "SIGSEQ")
* `keys`       the Zenoh key layout (state under grid cells, liveliness tokens)
* `state`      the state message robots exchange (schema v1) as plain typed values
* `truth`      the simulator's ground-truth file (schema v1)
* `mission_log` a robot's mission log (schema v1)

Every module here is pure (standard library only, no I/O) and checked by mypy in strict mode; the
wire formats are documented in docs/wire-formats.md. The adapters (pymavlink, zenoh) translate these
values to and from bytes; nothing else in the project spells a mode number or a key by hand.
"""
