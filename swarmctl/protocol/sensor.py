"""How the signal sensor is reported over MAVLink, with standard messages so any tool can graph it.

Once per control step a vehicle (or a sensor board on it) sends one NAMED_VALUE_FLOAT named
"SIG<k>" per target frequency k it detects (value: intensity I, Eq. 1; nothing beyond Rmax), then one
NAMED_VALUE_INT "SIGSEQ" whose value is the sample number, all with the same time_boot_ms. A frequency
missing from a sample was not detected.
"""

from __future__ import annotations

SIGNAL_PREFIX = "SIG"
SAMPLE_SEQ_NAME = "SIGSEQ"
NAME_MAX_CHARS = 10  # NAMED_VALUE_* name is char[10]


def signal_name(frequency: int) -> str:
    name = f"{SIGNAL_PREFIX}{frequency}"
    if len(name) > NAME_MAX_CHARS or frequency < 0:
        raise ValueError(f"frequency {frequency} does not fit a NAMED_VALUE name")
    return name


def frequency_of(name: str) -> int | None:
    """'SIG3' -> 3; anything else (including 'SIGSEQ') -> None."""
    digits = name[len(SIGNAL_PREFIX) :]
    if name.startswith(SIGNAL_PREFIX) and digits.isdigit():
        return int(digits)
    return None
