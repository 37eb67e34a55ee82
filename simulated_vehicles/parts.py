"""One swarm on several hosts: each host launches a *part* (a share of the vehicles and robots), and
every part's referee sees the whole swarm's ground truth.

* Parts split the swarm's robots into contiguous blocks (part 1 of 2 of 6 robots: ids 0-2, part 2:
  3-5); every host releases its vehicles where the whole swarm's robots would be (same scenario,
  same seed), so the targets and the release are the same everywhere.
* Each part's launch follows its own vehicle host's truth file and publishes it, through its router,
  on `swarmctl-referee/<swarm>/truth/<part>` (the ACL lets only routers carry that root: robots never
  see it). Each message carries the part's last TRUTH_WINDOW samples, so a part that
  missed some (a partition) catches up as soon as the link is back.
* `MergedTruth` joins every part's samples of a step into one sample of the whole swarm (robots in
  swarm order), with the vehicle hosts' own contact counts plus the contacts between robots of
  different hosts, which no single host can see (checked at each sample, once per step, by distance).
  The referee and the summary read it as they read one host's truth file, so every part judges
  captures identically and stops when the swarm has captured every target.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from swarmctl.protocol import truth as truth_schema
from swarmctl.protocol.truth import TruthSample

TRUTH_WINDOW = 64  # samples per message: a partition shorter than this many steps loses nothing


class BadPart(ValueError):
    """A --part that does not describe a share of the swarm."""


@dataclass(frozen=True)
class PartSpec:
    index: int  # 1-based
    parts: int
    fleet_size: int

    def __post_init__(self) -> None:
        if not 1 <= self.index <= self.parts or self.parts > self.fleet_size:
            raise BadPart(f"--part {self.index}/{self.parts} of {self.fleet_size} robots is not a share of the swarm")

    @staticmethod
    def parse(text: str, fleet_size: int) -> PartSpec:
        i, sep, p = text.partition("/")
        if not sep or not i.isdigit() or not p.isdigit():
            raise BadPart(f"--part expects I/P (this host's share, e.g. 1/2), got {text!r}")
        return PartSpec(int(i), int(p), fleet_size)

    def bounds(self, index: int) -> tuple[int, int]:
        """First robot id and count of part `index` (blocks as even as possible, the first ones larger)."""
        base, extra = divmod(self.fleet_size, self.parts)
        first = (index - 1) * base + min(index - 1, extra)
        return first, base + (1 if index - 1 < extra else 0)

    @property
    def first(self) -> int:
        return self.bounds(self.index)[0]

    @property
    def count(self) -> int:
        return self.bounds(self.index)[1]


def relay_payload(samples: deque[TruthSample]) -> bytes:
    return json.dumps({"samples": [s.to_line() for s in samples]}).encode()


class MergedTruth:
    """The whole swarm's truth from every part's (the local part's file, the others' relayed samples);
    the same interface the referee reads a TruthFollower by: samples, last_seq, poll, close."""

    def __init__(self, spec: PartSpec, local: Any, robot_radius_m: float, publish: Any, drain: Any):
        """`local` follows this part's truth file; `publish(bytes)` and `drain() -> [(key, bytes)]` are the
        relay's (swarmctl.runtime.zenoh_link.Relay)."""
        self.spec, self.local, self.robot_radius_m = spec, local, robot_radius_m
        self._publish, self._drain = publish, drain
        self.parts: dict[int, dict[int, TruthSample]] = {i: {} for i in range(1, spec.parts + 1)}
        self.samples: dict[int, TruthSample] = {}
        self.last_seq = -1
        self.bad_relays = 0
        self.cross_contacts = 0
        self.min_cross_distance_m = math.inf
        self._touching: set[tuple[int, int]] = set()
        self._window: deque[TruthSample] = deque(maxlen=TRUTH_WINDOW)
        self._published = -1

    def poll(self) -> None:
        self.local.poll()
        mine = self.parts[self.spec.index]
        for seq in sorted(s for s in self.local.samples if s > self._published):
            mine[seq] = self.local.samples[seq]
            self._window.append(self.local.samples[seq])
            self._published = seq
            self._publish(relay_payload(self._window))
        for key, payload in self._drain():
            self._take(key, payload)
        self._merge()

    def _take(self, key: str, payload: bytes) -> None:
        try:
            part = int(key.rsplit("/", 1)[-1])
            obj = json.loads(payload)
            if part == self.spec.index or part not in self.parts:
                return  # our own, echoed; or a part this swarm does not have
            for line in obj.get("samples", []):
                s = truth_schema.decode_line(line)
                if isinstance(s, TruthSample) and len(s.pos_m) == self.spec.bounds(part)[1]:
                    self.parts[part].setdefault(s.seq, s)
        except (ValueError, AttributeError, TypeError):
            self.bad_relays += 1  # counted and dropped: the referee keeps going

    def _merge(self) -> None:
        ready = set.intersection(*(set(p) for p in self.parts.values()))
        for seq in sorted(ready - set(self.samples)):
            rows = [self.parts[i][seq] for i in range(1, self.spec.parts + 1)]
            self._cross_contacts(seq, rows)
            self.samples[seq] = TruthSample(
                t_s=rows[self.spec.index - 1].t_s,
                seq=seq,
                pos_m=[p for r in rows for p in r.pos_m],
                target_distance_m=[d for r in rows for d in r.target_distance_m],
                sensed=[x for r in rows for x in r.sensed],
                robot_contacts=sum(r.robot_contacts for r in rows) + self.cross_contacts,
                target_contacts=sum(r.target_contacts for r in rows),
                modes=[m for r in rows for m in r.modes],
                armed=[a for r in rows for a in r.armed],
            )
            self.last_seq = max(self.last_seq, seq)

    def _cross_contacts(self, seq: int, rows: list[TruthSample]) -> None:
        """Robots of different hosts touching at this sample (counted once per touch, as the hosts count)."""
        owner = [i for i, r in enumerate(rows) for _ in r.pos_m]
        pos = [p for r in rows for p in r.pos_m]
        armed = [a for r in rows for a in r.armed]
        touching = set()
        for a in range(len(pos)):
            for b in range(a + 1, len(pos)):
                if owner[a] == owner[b] or self._over_parked(pos[a], armed[a], pos[b], armed[b]):
                    continue
                d = math.hypot(pos[a][0] - pos[b][0], pos[a][1] - pos[b][1])
                self.min_cross_distance_m = min(self.min_cross_distance_m, d)
                if d < 2 * self.robot_radius_m:
                    touching.add((a, b))
        self.cross_contacts += len(touching - self._touching)
        self._touching = touching

    def _over_parked(self, pa: list[float], armed_a: bool, pb: list[float], armed_b: bool) -> bool:
        """One robot parked (disarmed, on the ground) and the other two radii or more over it: no contact,
        as each host's world counts (simulated_vehicles.kinematics)."""
        clear = 2 * self.robot_radius_m
        return (not armed_a and pa[2] < self.robot_radius_m and pb[2] - pa[2] >= clear) or (
            not armed_b and pb[2] < self.robot_radius_m and pa[2] - pb[2] >= clear
        )

    def close(self) -> None:
        self.local.close()
