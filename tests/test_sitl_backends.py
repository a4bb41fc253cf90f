"""Vehicle backends: chosen by name, the kinematic one is the env's model, a bad name fails."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from follower_firmware.swarm import wrap_angle
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.backends import BACKENDS, BackendError, make_backend
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.dynamics import draw_noise, step
from swarm_sitl.model.scenario import noise_generator, sitl_episode


def test_kinematic_backend_is_the_envs_step_on_its_own_row() -> None:
    sc = load_scenario("keep")
    episode = sitl_episode(sc, 5)
    backend = make_backend("kinematic", sc, episode, 2)
    rng = noise_generator(episode)
    state = episode.setup.state.copy()
    gust = episode.setup.noise.gust0
    for command in [(1.0, 0.2), (-0.5, -0.4), (0.0, 0.0)]:
        eta, gust = draw_noise(rng, episode.setup.noise, gust)
        act = np.zeros((1, 6, 2))
        act[0, 2] = command
        state = step(state, act, eta, backend.params)
        backend.draw()
        backend.advance(command, backend.params)
        assert np.array_equal(backend.truth, state[0, 2])


def test_unknown_backend_is_refused() -> None:
    sc = load_scenario("keep")
    with pytest.raises(ValueError, match="backend must be one of"):
        make_backend("xplane", sc, sitl_episode(sc, 0), 0)
    assert BACKENDS == ("kinematic", "jsbsim")


def test_jsbsim_starts_airborne_where_the_episode_starts_and_holds_level_flight() -> None:
    pytest.importorskip("jsbsim")
    sc = load_scenario("keep", ["noise.sigma_xy_mps=0"])  # no gusts: level flight, held
    episode = sitl_episode(sc, 1)
    backend = make_backend("jsbsim", sc, episode, 3)
    start = episode.setup.state[0, 3]
    assert np.allclose(backend.truth[:5], start[:5], atol=1e-6)
    for _ in range(20):  # 10 s, no trimmer: the loops fly the untrimmed start
        backend.draw()
        backend.advance((0.0, 0.0), backend.params)
    alt_m = backend.fdm["position/h-sl-ft"] * 0.3048
    assert abs(alt_m - backend.alt_ref_m) < 3.0
    assert abs(backend.truth[4] - 15.0) < 0.5
    assert abs(backend.truth[3]) < 0.02
    assert abs(wrap_angle(backend.truth[2] - start[2])) < 0.02


def test_jsbsim_divergence_ends_with_a_reason(monkeypatch) -> None:
    pytest.importorskip("jsbsim")
    from follower_firmware.surfaces import AirState, Surfaces
    from swarm_sitl.backends.jsbsim_fdm import FdmConfig, divergence

    sc = load_scenario("keep")
    backend = make_backend("jsbsim", sc, sitl_episode(sc, 0), 0)
    monkeypatch.setattr(backend.loops, "step", lambda *a: Surfaces(1.0, 0.0, 0.0, 0.5))
    with pytest.raises(BackendError, match=r"JSBSim FDM diverged at t=.*: bank"):
        for _ in range(20):
            backend.advance((0.0, 0.0), backend.params)
    air = AirState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float("nan"), 684.0, 0.0)
    assert divergence(air, np.zeros(6), 684.0, FdmConfig()) == "NaN in the FDM state"


def test_sitl_backend_jsbsim_without_jsbsim_says_how_to_repair(tmp_path) -> None:
    code = ("import sys\nsys.modules['jsbsim'] = None\nfrom leader_brain.cli import main\n"
            f"sys.exit(main(['sitl', '--backend', 'jsbsim', '--log-dir', "
            f"{str(tmp_path / 'r')!r}]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "swarm sitl: error: jsbsim is not installed, but the core install brings it: "
        "reinstall with pip install 'swarm-sitl'"]


def test_lockstep_jsbsim_flight_of_the_slot_controller(tmp_path) -> None:
    pytest.importorskip("jsbsim")
    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot",
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path, backend="jsbsim")
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    assert flight.summary is not None
    assert flight.summary["outcome"] == "success"
    assert flight.summary["collisions"] == 0


def test_in_process_jsbsim_eval_flies_the_kinematic_cores_episodes(capsys) -> None:
    pytest.importorskip("jsbsim")
    import json

    from leader_brain.cli import main
    from leader_brain.learning.core import FormationCore
    from leader_brain.learning.jsbsim_core import JsbsimCore

    sc = load_scenario("keep")
    kin, fdm = FormationCore(sc, 3), JsbsimCore(sc, 3, workers=2)
    try:
        kin.reset(seed=7)
        fdm.reset(seed=7)
        assert np.allclose(fdm.state[..., :5], kin.state[..., :5], atol=1e-6)
    finally:
        fdm.close()
    assert main(["eval", "--controller", "slot", "--episodes", "2", "--backend", "jsbsim",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == "jsbsim" and out["fdm_diverged"] == 0
    assert out["success_rate"] == 1.0


def test_telemetry_carries_the_airframes_altitude_pitch_and_climb() -> None:
    from follower_firmware.params import FirmwareParams, Home
    from follower_firmware.telemetry import AirData, fast_telemetry

    state = np.array([10.0, 20.0, 0.5, 0.1, 15.0, 0.0])
    air = AirData(690.5, 0.06, 0.01, 0.2, 1.5, 14.0, 7.0, 12.0, 0.3)
    pos, att, hud, local = fast_telemetry(1.0, state, (0.0, 0.0), FirmwareParams(), Home(), air)
    assert pos.alt == 690500 and pos.relative_alt == 106500 and pos.vz == -150
    assert (pos.vx, pos.vy) == (700, 1200)
    assert local.z == pytest.approx(-106.5) and local.vz == pytest.approx(-1.5)
    assert att.pitch == pytest.approx(0.06) and att.yawspeed == pytest.approx(0.2)
    assert hud.climb == pytest.approx(1.5) and hud.groundspeed == pytest.approx(14.0)
    assert hud.throttle == 30 and hud.airspeed == pytest.approx(15.0)
    pytest.importorskip("jsbsim")
    sc = load_scenario("keep")
    backend = make_backend("jsbsim", sc, sitl_episode(sc, 0), 0)
    backend.advance((0.0, 0.0), backend.params)
    data = backend.air_data
    assert data is not None and abs(data.alt_msl_m - backend.alt_ref_m) < 2.0
    assert 0.0 < data.pitch_rad < 0.15


def test_jsbsim_eval_json_is_clean_json_on_stdout() -> None:
    # JSBSim's C++ banner goes to the process's stdout unless silenced.
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", "eval", "--controller",
                           "slot", "--episodes", "2", "--backend", "jsbsim", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["backend"] == "jsbsim"
