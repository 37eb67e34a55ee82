"""MAVLink frames over UDP, for the tools that read and write datagrams themselves (the vehicle host,
swarm-gcs) rather than through pymavlink's `mavutil`.

* A datagram may hold many frames (a vehicle host packs a loop pass's frames for one address into
  one: mavlink/mavlink#476); `parse_datagram` gives every one.
* `next_frame` packs a message as its sender's next frame. pymavlink's `pack()` does not advance the
  encoder's sequence number (its `MAVLink.send` does, after writing to a file), and the sequence
  number is what MAVProxy and QGroundControl measure a link's loss by: frames all numbered 0 read as
  255 lost in 256.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav


def parse_datagram(data: bytes) -> list[Any]:
    """Every frame of one UDP datagram, a BAD_DATA for each broken one, and one BAD_DATA for the whole
    datagram if pymavlink gives up on it (it raises assorted errors on hostile input). A fresh parser
    each time: a truncated frame must not poison the next datagram."""
    p = mav.MAVLink(None, srcSystem=0, srcComponent=0)
    p.robust_parsing = True
    try:
        return p.parse_buffer(data) or []
    except Exception:
        return [mav.MAVLink_bad_data(data, "unparseable")]


def next_frame(msg: Any, encoder: Any) -> bytes:
    """`msg` packed (and signed, if the encoder signs) as the next frame of `encoder`'s sender: the
    sequence number advances (mod 256), as `MAVLink.send` advances it."""
    data: bytes = msg.pack(encoder)
    encoder.seq = (encoder.seq + 1) % 256
    return data
