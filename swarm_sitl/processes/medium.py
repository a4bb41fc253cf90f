"""The SITL radio's air: who hears a transmission, and when it is delivered.

:class:`Medium` decides who hears each air packet a vehicle transmits: every other UAV
closer than ``d_com`` to the sender *at that moment*, minus the losses of the radio model
(``swarm_sitl.model.radio_model``: loss per link, one delay per transmission burst,
duplicates), drawn on the radio's own seeded stream; the Gilbert-Elliott link states run on
the simulation time each transmission is made at.

:class:`Schedule` holds what is in the air until it is due: the copies in flight of the
lockstep clock (on simulation time; without radio delay a copy is due the instant it is
sent) and the realtime clock's late datagrams (on wall time). Copies due at one instant come
out in the order they were put in, so a receiver hears one sender's packets in send order.

The radio process (``swarm_sitl.processes.radio``) drives both.
"""

from __future__ import annotations

import heapq
import itertools
import math
from typing import Generic, TypeVar

import numpy as np

from follower_firmware.messages import unpack_air
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model import radio_model
from swarm_sitl.model.radio_model import RadioParams
from swarm_sitl.processes.summary import MediumStats

SAME_INSTANT_S = 1e-9
"""due times closer than this are one instant (sums of delays differ in the last bits)"""

T = TypeVar("T")


class Medium:
    """Who hears a transmission, and when: range at the sender's instant, then the radio
    model (``swarm_sitl.model.radio_model``: loss per link, one delay per transmission, duplicates).
    """

    def __init__(self, d_com_m: float, radio: RadioParams, seed: int) -> None:
        self.d_com_m = d_com_m
        self.radio = radio
        self.loss_prob = radio_model.mean_loss_prob(radio)
        # A stream of its own, so loss never shifts the vehicles' noise draws.
        self.rng = np.random.default_rng([seed, 0x5AD10])
        self.links = radio_model.LinkStates(radio, (NUM_UAVS, NUM_UAVS))
        self.transmissions = 0
        self.deliveries = 0
        self.losses = 0
        self.duplicates = 0
        self.packets_dropped = 0
        self.bad_packets = 0

    def in_range(self, sender: int, pos_m: np.ndarray) -> list[int]:
        """Nodes closer than d_com to ``sender`` (positions ``(6, 2)``), in index order."""
        # Plain floats: for six nodes this is several times faster than numpy, and every
        # microsecond here is on the realtime transit path.
        sx, sy = float(pos_m[sender, 0]), float(pos_m[sender, 1])
        return [n for n in range(NUM_UAVS) if n != sender
                and math.hypot(float(pos_m[n, 0]) - sx, float(pos_m[n, 1]) - sy) < self.d_com_m]

    def transmit(self, sender: int, packets: list[bytes], reach: list[int],
                 now_s: float) -> list[tuple[int, float, bytes]]:
        """(receiver, delay_s, packet) of every copy that arrives of what ``sender`` sends
        at simulation ``now_s``: each packet is one transmission, heard by ``reach`` minus
        the lost. The burst takes one delay (a radio sends it in order, and MAVLink signing
        drops a frame older than one already heard from its stream); a duplicate arrives
        one more delay later."""
        if not packets:
            return []
        delay = float(radio_model.delays_s(self.rng, (1,), self.radio)[0])
        out: list[tuple[int, float, bytes]] = []
        for packet in packets:
            heard = self._hear(sender, packet, reach, now_s)
            twice = radio_model.duplicated(self.rng, (len(heard),), self.radio)
            again = radio_model.delays_s(self.rng, (int(twice.sum()),), self.radio)
            self.duplicates += int(twice.sum())
            out += [(n, delay, packet) for n in heard]
            out += [(n, delay + float(d), packet)
                    for n, d in zip([n for n, t in zip(heard, twice, strict=True) if t], again,
                                    strict=True)]
        return out

    def _hear(self, sender: int, packet: bytes, reach: list[int], now_s: float) -> list[int]:
        """One transmission: who of ``reach`` hears it (the counters follow)."""
        self.transmissions += 1
        try:
            next_hop = unpack_air(packet).next_hop
        except ValueError:
            self.bad_packets += 1
            next_hop = None
        out = reach
        if self.radio.lossy and reach:
            idx = np.array(reach)
            bad = self.links.at(self.rng, (np.full(idx.size, sender), idx), now_s)
            lost = radio_model.lost(self.rng, bad, (idx.size,), self.radio)
            out = [n for n, gone in zip(reach, lost, strict=True) if not gone]
            self.losses += len(reach) - len(out)
        self.deliveries += len(out)
        if next_hop is not None and next_hop not in out:
            self.packets_dropped += 1
        return out

    def stats(self) -> MediumStats:
        """Counters for the summary."""
        return {"transmissions": self.transmissions, "deliveries": self.deliveries,
                "losses": self.losses, "duplicates": self.duplicates,
                "packets_dropped": self.packets_dropped, "bad_packets": self.bad_packets}


class Schedule(Generic[T]):
    """Items in the air, each until its due time; at one instant, first in, first out.

    The order of putting in is the tie-break, so items themselves are never compared.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._order = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def put(self, due_s: float, item: T) -> None:
        """Hold ``item`` until ``due_s``."""
        heapq.heappush(self._heap, (due_s, next(self._order), item))

    def next_due_s(self) -> float:
        """The earliest due time (the schedule must not be empty)."""
        return self._heap[0][0]

    def pop_until(self, until_s: float) -> list[T]:
        """Take out everything due by ``until_s``, in due order."""
        out = []
        while self._heap and self._heap[0][0] <= until_s:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def pop_instant(self, until_s: float) -> tuple[float, list[T]] | None:
        """Take out what is due at the earliest instant, if that is by ``until_s``: (that
        instant, the items in the order they were put in); None if nothing is due."""
        if not self._heap or self._heap[0][0] > until_s + SAME_INSTANT_S:
            return None
        due_s = self._heap[0][0]
        now = []
        while self._heap and self._heap[0][0] <= due_s + SAME_INSTANT_S:
            now.append(heapq.heappop(self._heap))
        # Not by due time: one instant reached by different sums of delays differs in its
        # last bits, and that must not put a later packet before an earlier one.
        return due_s, [item for _, _, item in sorted(now, key=lambda entry: entry[1])]
