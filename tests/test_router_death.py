"""The ground-station router's death during a flight is reported, not silent."""

from __future__ import annotations

import socket
from pathlib import Path

from endpoints import free_endpoint_base

from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.launcher import free_udp_ports


def test_a_router_that_cannot_bind_its_endpoint_is_reported_in_the_summary(
        tmp_path: Path) -> None:
    """Another program holds vehicle 1's TCP endpoint: the router exits at start-up; the
    flight goes on (the station's view is lost, not the flight) and the summary says so."""
    base = free_endpoint_base(10, socket.SOCK_STREAM)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind(("127.0.0.1", base))
        holder.listen()
        spec = FlightSpec(scenario=load_scenario("keep"), seed=2, controller="slot",
                          clock="lockstep", duration_s=3.0,
                          gcs_url=f"udpout:127.0.0.1:{free_udp_ports(1)[0]}",
                          log_dir=tmp_path, gcs_tcp_base=base, gcs_udp_base=0)
        flight = fly(spec)
    assert flight.result.ok, flight.result.message
    lost = flight.summary["helpers_lost"]
    assert list(lost) == ["gcs router"]
    assert "a port it serves was taken" in lost["gcs router"]
    assert "gcs_router.log" in lost["gcs router"]
