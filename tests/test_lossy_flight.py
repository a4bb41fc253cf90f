"""Flying through a lossy, slow radio: setpoint targets, the wings-level fallback, and the
slot controller at the radio issue's cell (10 % loss, 100 +- 20 ms)."""

from __future__ import annotations

import numpy as np
import pytest

from follower_firmware.messages import encode_setpoint
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from leader_brain.commands.eval import controller_act_fn
from leader_brain.learning.evaluate import evaluate
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.dynamics import ModelParams, step

SUBSTEP_S = 0.1


def fly_node(node: FirmwareNode, state: np.ndarray, start_s: float, end_s: float
             ) -> np.ndarray:
    """Integrate the keep scenario's model under the node's commands, one substep at a time
    (as a lockstep SITL vehicle does), without noise."""
    fine = ModelParams.from_config(load_scenario("keep").model)._replace(dt_s=SUBSTEP_S,
                                                                         substeps=1)
    t = start_s
    while t < end_s - 1e-9:
        cmd = np.asarray(node.update(t, state).command)
        state = step(state[None, None], cmd[None, None], np.zeros((1, 1, 4)), fine)[0, 0]
        t = round(t + SUBSTEP_S, 9)
    return state


def firmware() -> FirmwareNode:
    return FirmwareNode(2, FirmwareParams(steer_floor_s=SUBSTEP_S), Home())


def test_a_follower_ends_its_period_where_the_leader_wants_it_despite_a_wrong_estimate() -> None:
    # The leader believes w = 0 and v = 15 (a stale state); the vehicle is at w = 0.1, v = 16.
    node = firmware()
    p = node.params
    state = np.array([0.0, 0.0, 1.57, 0.05, 16.0, 0.1])
    node.receive_companion(encode_setpoint(2, 1.0, 0.2, 0.0, p, v_end_mps=15.5), 0.0)
    end = fly_node(node, state, 0.0, p.uplink_period_s)
    # targets: w_end = 0 + 0.2 * 0.5, v_end = 15.5; flying the accelerations as sent would
    # end at w = 0.2 and v = 16.5
    assert end[5] == pytest.approx(0.1, abs=1e-6)
    assert end[4] == pytest.approx(15.5, abs=1e-6)


def test_a_lost_setpoint_levels_the_wings_at_the_speed_held() -> None:
    node = firmware()
    p = node.params
    state = np.array([0.0, 0.0, 1.57, 0.3, 15.0, 0.0])  # banked 17 deg, roll rate 0
    node.receive_companion(encode_setpoint(2, 0.0, 0.0, 0.0, p, v_end_mps=15.0), 0.0)
    end = fly_node(node, state, 0.0, 1.4)  # the next setpoints never come; no failsafe yet
    assert node.mode.name == "GUIDED"
    assert abs(end[3]) < 0.2  # rolling back toward level (holding the bank kept 0.3)
    assert end[4] == pytest.approx(15.0)


@pytest.mark.parametrize("sets, floor", [
    (["comm.loss_prob=0.1", "comm.latency_s=0.1", "comm.jitter_s=0.02"], 0.95),
    (["comm.loss_prob=0.2"], 0.85),
    (["comm.latency_s=0.2", "comm.jitter_s=0.04"], 0.95),
])
def test_slot_controller_flies_through_loss_and_latency_in_the_env(sets: list[str],
                                                                  floor: float) -> None:
    # Before setpoints carried targets and lapsed into wings level (measured on these
    # episodes): 21.5 %, 4.5 % and 34 %.
    sc = load_scenario("keep", sets)
    act, _ = controller_act_fn("slot", sc)
    stats = evaluate(act, sc, 200, seed=4242).stats
    assert stats["success_rate"] >= floor, stats["success_rate"]
