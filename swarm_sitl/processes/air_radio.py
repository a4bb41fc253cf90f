"""The radio medium of a companion run: ``swarm follower`` processes on the air.

The same medium and judge as every realtime run (:class:`~swarm_sitl.processes.radio.Radio`),
with the followers' radios served here directly: UAV N's modem is a UDP port on 127.0.0.1
(``RunConfig.modem_ports``), the one ``--radio-peer`` of its follower's ``--radio udp:``.
Each datagram from the follower is one air packet, delivered to the modems of the UAVs in
range of N's airframe (positions from the airframes' TRUTH,
``swarm_sitl.processes.air_node``) with the scenario's loss and delay, one datagram per
packet; datagrams from any other address are dropped (``strangers``). One hop of the air is
then one process to another and back, as in the SITL's own vehicles.

Only the start differs, since the followers and ``swarm fly`` start on their own:

1. every airframe says HELLO once its follower is on its port (up to
   :data:`READY_TIMEOUT_S`: a loaded machine starts twelve Python processes at once); then
   FIX to all, from which the airframes report their positions, so the six followers'
   firmware starts flying at about the same instant;
2. the air is open (delivered by range from the initial formation, as in flight) while
   ``swarm fly`` hears the six and makes its start-up checks; its first setpoint in the air,
   a ``SET_ATTITUDE_TARGET`` that the leader's follower transmits, is the flight's start: GO
   to all, simulation time 0 shortly after, physics from the warm-up's end.

Nothing of this reaches the followers or ``swarm fly``: they see an autopilot on a serial
port and a mesh radio, as on an aircraft.
"""

from __future__ import annotations

import select
import socket
import sys
import time
from collections.abc import Iterable

from follower_firmware.companion.sync import msgid_of
from follower_firmware.messages import unpack_air
from swarm_sitl.processes import wire
from swarm_sitl.processes.medium import Schedule
from swarm_sitl.processes.radio import START_DELAY_S, Radio, RadioError
from swarm_sitl.processes.radio import main as radio_main
from swarm_sitl.processes.run_config import HOST, RunConfig

READY_TIMEOUT_S = 120.0
"""wall seconds for every follower to reach its autopilot's port"""
GO_TIMEOUT_S = 120.0
"""wall seconds from the fix for the leader's first setpoint (``swarm fly``'s start-up checks
wait up to its ``--heard-s`` for the six)"""
SETPOINT_MSGID = 82
"""SET_ATTITUDE_TARGET"""


def carries_setpoint(data: bytes) -> bool:
    """Is this air packet a SET_ATTITUDE_TARGET (from its header)?"""
    try:
        return msgid_of(unpack_air(data).payload) == SETPOINT_MSGID
    except ValueError:
        return False  # not an envelope: the medium counts it, it starts nothing


class CompanionRadio(Radio):
    """The realtime radio with the followers' modems and a companion run's start (module
    doc)."""

    started_wall = 0.0
    """``time.monotonic()`` when it began to wait for the followers (for its log lines)"""

    def __init__(self, cfg: RunConfig) -> None:
        super().__init__(cfg)
        self.modems: list[socket.socket] = []
        try:
            for port in cfg.modem_ports:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.modems.append(sock)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                sock.bind((HOST, port))
        except OSError:
            for sock in self.modems:
                sock.close()
            self.chan.close()
            raise
        self.node_of_modem = {sock: node for node, sock in enumerate(self.modems)}
        self.followers = [(HOST, p) for p in cfg.companion_radio_ports]
        self.strangers = 0
        """datagrams on a modem from anyone but its follower (dropped unread)"""
        self.leader_spoke = False
        """the leader's follower has transmitted a setpoint (the flight's start)"""

    @property
    def air_sources(self) -> list[object]:
        """The six modems."""
        return list(self.modems)

    def _air_in(self, src: object, now_s: float, late: Schedule[tuple[int, bytes]]) -> None:
        """What follower N transmitted (one packet per datagram), into the medium."""
        assert isinstance(src, socket.socket)
        node = self.node_of_modem[src]
        for _ in range(wire.DRAIN_LIMIT):
            try:
                data, addr = src.recvfrom(wire.MAX_DATAGRAM, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            except ConnectionRefusedError:
                continue  # an earlier datagram to a follower not listening
            if (str(addr[0]), int(addr[1])) != self.followers[node]:
                self.strangers += 1
                continue
            if node == 0 and not self.leader_spoke:
                self.leader_spoke = carries_setpoint(data)
            if node not in self.lost:
                self._forward(wire.Message(wire.AIR, node=node, packets=((node, data),)),
                              now_s, late)

    def _send_air(self, node: int, datagram: bytes) -> None:
        """Each packet of an AIR message to follower ``node``'s radio, from its modem."""
        for _, packet in wire.decode(datagram).packets:
            try:
                self.modems[node].sendto(packet, self.followers[node])
            except ConnectionRefusedError:
                continue  # the follower is not (yet, or any more) listening

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Every follower on its port, then the fix."""
        self.started_wall = time.monotonic()
        super().wait_ready(timeout_s)
        for node in self.alive:
            self.chan.send(wire.fix_msg(), self.addr[node])
        print(f"radio: every follower is on its autopilot's port; fix "
              f"({time.monotonic() - self.started_wall:.1f} s)", file=sys.stderr, flush=True)

    def start_realtime(self) -> float:
        """Open the air until the leader's first setpoint; GO; returns the flight's epoch."""
        late: Schedule[tuple[int, bytes]] = Schedule()
        deadline = time.monotonic() + GO_TIMEOUT_S
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RadioError(f"no setpoint from the leader within {GO_TIMEOUT_S:.0f} s "
                                 "of the fix (is swarm fly running? see leader.log)")
            wake = left if not late else min(left, max(0.0, late.next_due_s()
                                                       - time.monotonic()))
            ready = select.select([self.chan, *self.modems], [], [], wake)[0]  # type: ignore[type-var]
            for node, datagram in late.pop_until(time.monotonic()):
                self._send_air(node, datagram)
            for src in ready:
                if src is not self.chan:
                    self._air_in(src, 0.0, late)
            if self.leader_spoke:
                return self._go()
            for msg in self._recv_all() if self.chan in ready else []:
                if msg.kind == wire.TRUTH:
                    self.states[msg.node] = msg.state
                    self.pos_m[msg.node] = msg.state[:2]
                else:
                    self._take(msg)

    def _go(self) -> float:
        epoch = time.monotonic() + START_DELAY_S
        for node in self.alive:
            self.chan.send(wire.go_msg(epoch), self.addr[node])
        print(f"radio: the leader's first setpoint is in the air; go "
              f"({time.monotonic() - self.started_wall:.1f} s)", file=sys.stderr, flush=True)
        return epoch


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m swarm_sitl.processes.air_radio --config run.json``."""
    return radio_main(argv, CompanionRadio)


if __name__ == "__main__":
    sys.exit(main())
