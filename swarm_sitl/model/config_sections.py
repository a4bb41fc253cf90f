"""The frozen sections of a scenario (``configs/scenarios/*.toml``) and their constraints.

Each constraint is checked when the dataclass is built, and a failure names the field and
what is allowed. Loading, ``--set`` overrides and TOML output are
:mod:`swarm_sitl.model.config`'s, which re-exports every name here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from follower_firmware.kinematics import FlightLimits
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model import turbulence
from swarm_sitl.model.config_domains import ConfigError, show
from swarm_sitl.model.radio_model import LOSS_MODELS, RadioParams
from swarm_sitl.model.sensor import SensorConfig

TASKS = ("keep", "change", "obstacle")
REWARD_MODES = ("default", "paper")
COMM_VARIANTS = ("protocol", "flooding", "direct")
SLOT_FRAMES = ("world", "leader")
DTYPES = ("float64", "float32")


def _require(cond: bool, name: str, message: str) -> None:
    if not cond:
        raise ConfigError(f"{name}: {message}")


@dataclass(frozen=True)
class ModelConfig:
    """Kinematic model limits and integration (docs/design.md, "The model")."""

    dt_s: float = 0.5
    """decision step in seconds (paper: 0.5)"""
    substeps: int = 5
    """semi-implicit Euler substeps per decision step"""
    # The TOML keys of the flight limits (degrees where a person writes them); the
    # defaults are FlightLimits', the one record of them.
    g_mps2: float = FlightLimits.g_mps2
    v_min_mps: float = FlightLimits.v_min_mps
    v_max_mps: float = FlightLimits.v_max_mps
    phi_max_deg: float = math.degrees(FlightLimits.phi_max_rad)
    w_max_degps: float = math.degrees(FlightLimits.w_max_radps)
    a_v_max_mps2: float = FlightLimits.a_v_max_mps2
    alpha_phi_max_radps2: float = FlightLimits.alpha_phi_max_radps2
    dtype: str = "float64"

    def __post_init__(self) -> None:
        _require(self.dt_s > 0, "model.dt_s", f"must be > 0, got {self.dt_s}")
        _require(self.substeps >= 1, "model.substeps", f"must be >= 1, got {self.substeps}")
        _require(self.v_min_mps > 0, "model.v_min_mps", f"must be > 0, got {self.v_min_mps}")
        _require(
            self.v_min_mps <= self.v_max_mps,
            "model.v_min_mps",
            f"must be <= model.v_max_mps ({self.v_min_mps} > {self.v_max_mps})",
        )
        _require(0 < self.phi_max_deg < 90, "model.phi_max_deg", "must be in (0, 90)")
        for name in ("w_max_degps", "a_v_max_mps2", "alpha_phi_max_radps2", "g_mps2"):
            _require(getattr(self, name) > 0, f"model.{name}", "must be > 0")
        _require(self.dtype in DTYPES, "model.dtype",
                 f"must be one of {DTYPES}, got {show(self.dtype)}")

    @property
    def limits(self) -> FlightLimits:
        """The flight limits in SI units."""
        return FlightLimits(
            v_min_mps=self.v_min_mps, v_max_mps=self.v_max_mps,
            phi_max_rad=math.radians(self.phi_max_deg),
            w_max_radps=math.radians(self.w_max_degps), a_v_max_mps2=self.a_v_max_mps2,
            alpha_phi_max_radps2=self.alpha_phi_max_radps2, g_mps2=self.g_mps2)


@dataclass(frozen=True)
class DisturbanceConfig:
    """The ``[disturbance]`` section: the air the UAVs fly in (a steady wind plus Dryden
    turbulence, :mod:`swarm_sitl.model.turbulence`) and the heading and roll rate noise.

    The turbulence is named by its level (``turbulence``: MIL-F-8785C's light, moderate or
    severe at ``alt_m`` above ground) or by its intensity ``sigma_uv_mps``; its scale length
    is the standard's at ``alt_m`` unless ``length_m`` gives one (at 100 m, light is
    1.07 m/s, moderate 2.13). The section was ``[noise]`` and the intensity ``sigma_xy_mps``;
    both old names are still read, one for one (``swarm_sitl.model.config_aliases``).
    """

    sigma_uv_mps: float = 1.0
    """Dryden horizontal turbulence intensity sigma_u = sigma_v, m/s (ignored when
    ``turbulence`` names a level)"""
    sigma_psi_radps: float = 0.02
    sigma_phi_radps: float = 0.02
    wind_x_mps: float = 0.0
    """steady wind, east"""
    wind_y_mps: float = 0.0
    """steady wind, north"""
    turbulence: str = ""
    """a MIL-F-8785C level (none, light, moderate, severe) at ``alt_m``, or empty"""
    alt_m: float = 100.0
    """height above ground the standard's intensity and scale length are taken at"""
    length_m: float = 0.0
    """the turbulence's horizontal scale length L_u; 0 means the standard's at ``alt_m``"""

    def __post_init__(self) -> None:
        for name in ("sigma_uv_mps", "sigma_psi_radps", "sigma_phi_radps", "length_m"):
            _require(getattr(self, name) >= 0, f"disturbance.{name}", "must be >= 0")
        _require(self.turbulence in ("", *turbulence.LEVEL_W20_KT), "disturbance.turbulence",
                 f"must be one of {', '.join(turbulence.LEVEL_W20_KT)} (or empty), "
                 f"got {show(self.turbulence)}")
        _require(0 <= self.alt_m <= turbulence.LOW_ALTITUDE_MAX_M, "disturbance.alt_m",
                 f"must be in [0, {turbulence.LOW_ALTITUDE_MAX_M:.1f}] (the standard's low "
                 f"altitude, 1000 ft), got {show(self.alt_m)}")

    @property
    def turbulence_sigma_mps(self) -> float:
        """The turbulence's horizontal intensity flown: the level's, else ``sigma_uv_mps``."""
        if self.turbulence:
            return turbulence.level(self.turbulence, self.alt_m).sigma_uv_mps
        return self.sigma_uv_mps

    @property
    def sigma_xy_mps(self) -> float:
        """``sigma_uv_mps`` under its old name (code written against it reads on)."""
        return self.sigma_uv_mps

    @property
    def length_uv_m(self) -> float:
        """The turbulence's horizontal scale length L_u."""
        if self.length_m > 0:
            return self.length_m
        return turbulence.low_altitude(self.alt_m, 0.0).length_uv_m


@dataclass(frozen=True)
class FormationConfig:
    """Initial leader pose and the follower slots.

    A slot is a baseline through the leader: ``bearing_deg`` counter-clockwise from the
    flight direction, and a length along it.
    """

    leader_x_m: float = 200.0
    leader_y_m: float = -400.0
    heading_deg: float = 90.0
    """initial heading psi, counter-clockwise from east (90 = north)"""
    speed_mps: float = 15.0
    slot_bearing_deg: tuple[float, ...] = (60.0, 60.0, -60.0, -60.0, 180.0)
    slot_length_m: tuple[float, ...] = (20.0, 40.0, 20.0, 40.0, 18.0)
    goal_bearing_deg: tuple[float, ...] = ()
    """slots to fly to (the change task's column); empty means the initial slots"""
    goal_length_m: tuple[float, ...] = ()
    slot_frame: str = "world"
    """'world': slots fixed at the initial heading (paper); 'leader': rotate with the leader"""

    def __post_init__(self) -> None:
        n = NUM_UAVS - 1
        _require(len(self.slot_bearing_deg) == n, "formation.slot_bearing_deg", f"needs {n} values")
        _require(len(self.slot_length_m) == n, "formation.slot_length_m", f"needs {n} values")
        _require(all(v > 0 for v in self.slot_length_m), "formation.slot_length_m", "must be > 0")
        _require(len(self.goal_bearing_deg) in (0, n), "formation.goal_bearing_deg",
                 f"needs {n} values, or none (then the initial slots are the goal)")
        _require(len(self.goal_length_m) == len(self.goal_bearing_deg), "formation.goal_length_m",
                 "needs as many values as formation.goal_bearing_deg")
        _require(all(v > 0 for v in self.goal_length_m), "formation.goal_length_m", "must be > 0")
        _require(
            self.slot_frame in SLOT_FRAMES,
            "formation.slot_frame",
            f"must be one of {SLOT_FRAMES}, got {show(self.slot_frame)}",
        )
        _require(self.speed_mps > 0, "formation.speed_mps", "must be > 0")

    @property
    def goal_slots(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(bearing_deg, length_m) of the slots the followers should hold."""
        if self.goal_length_m:
            return self.goal_bearing_deg, self.goal_length_m
        return self.slot_bearing_deg, self.slot_length_m


@dataclass(frozen=True)
class TargetConfig:
    """The target circle; the leader entering it is success."""

    x_m: float = 200.0
    y_m: float = 400.0
    radius_m: float = 40.0

    def __post_init__(self) -> None:
        _require(self.radius_m > 0, "target.radius_m", "must be > 0")


@dataclass(frozen=True)
class ObstacleConfig:
    """A circular obstacle (only used by the obstacle task)."""

    x_m: float = 200.0
    y_m: float = 0.0
    radius_m: float = 0.0
    """0 disables the obstacle"""

    def __post_init__(self) -> None:
        _require(self.radius_m >= 0, "obstacle.radius_m", "must be >= 0")


@dataclass(frozen=True)
class CommConfig:
    """Radio range, crash distance and which relay scheme the env models."""

    d_com_m: float = 30.0
    d_cra_m: float = 3.0
    variant: str = "protocol"
    """'protocol' (docs/design.md, "The protocol"), 'flooding', or 'direct' (no relays)"""
    loss_model: str = "bernoulli"
    """'bernoulli' (each packet lost with loss_prob) or 'gilbert_elliott' (bursts: each
    directed link good or bad on simulation time, the ge_* fields); swarm_sitl.model.radio_model"""
    loss_prob: float = 0.0
    """bernoulli: probability that one packet is lost on one link (one hop), in the env and
    the SITL radio alike: states up the uplink, setpoints down the downlink"""
    ge_good_loss_prob: float = 0.0
    """gilbert_elliott: loss probability in the good state"""
    ge_bad_loss_prob: float = 1.0
    """gilbert_elliott: loss probability in the bad state"""
    ge_good_mean_s: float = 10.0
    """gilbert_elliott: mean time a link stays good"""
    ge_bad_mean_s: float = 1.0
    """gilbert_elliott: mean time a link stays bad (the mean burst length)"""
    latency_s: float = 0.0
    """delay of one transmission (one hop), in simulation time, both clocks and the env"""
    jitter_s: float = 0.0
    """the delay is uniform in latency_s +- jitter_s (reordering arises from it)"""
    duplicate_prob: float = 0.0
    """probability that a delivered packet is delivered again, one more delay later"""

    def __post_init__(self) -> None:
        _require(self.d_cra_m > 0, "comm.d_cra_m", "must be > 0")
        _require(self.d_com_m > self.d_cra_m, "comm.d_com_m", "must be > comm.d_cra_m")
        _require(
            self.variant in COMM_VARIANTS,
            "comm.variant",
            f"must be one of {COMM_VARIANTS}, got {show(self.variant)}",
        )
        _require(self.loss_model in LOSS_MODELS, "comm.loss_model",
                 f"must be one of {LOSS_MODELS}, got {show(self.loss_model)}")
        _require(0.0 <= self.loss_prob < 1.0, "comm.loss_prob", "must be in [0, 1)")
        _require(self.loss_model == "bernoulli" or self.loss_prob == 0, "comm.loss_prob",
                 "is the bernoulli model's; with comm.loss_model=gilbert_elliott set "
                 "comm.ge_good_loss_prob and comm.ge_bad_loss_prob instead")
        for name in ("ge_good_loss_prob", "ge_bad_loss_prob", "duplicate_prob"):
            _require(0.0 <= getattr(self, name) <= 1.0, f"comm.{name}", "must be in [0, 1]")
        for name in ("ge_good_mean_s", "ge_bad_mean_s"):
            _require(getattr(self, name) > 0, f"comm.{name}", "must be > 0 seconds")
        _require(0.0 <= self.latency_s < 1.0, "comm.latency_s", "must be in [0, 1) seconds")
        _require(0.0 <= self.jitter_s <= self.latency_s, "comm.jitter_s",
                 f"must be in [0, comm.latency_s] (a delay is never negative), got "
                 f"{self.jitter_s} with comm.latency_s = {self.latency_s}")

    @property
    def radio(self) -> RadioParams:
        """The radio model's parameters (``swarm_sitl.model.radio_model``): the ``[comm]`` fields
        of the same names, copied by name so a field added to both cannot land in another."""
        return RadioParams(**{f.name: getattr(self, f.name)
                              for f in dataclasses.fields(RadioParams)})


@dataclass(frozen=True)
class RandomizationConfig:
    """Per-episode randomization; ``swarm eval`` and training both use it unless disabled."""

    enabled: bool = True
    start_xy_m: float = 50.0
    """leader start offset, uniform in +-start_xy_m per axis"""
    start_heading_deg: float = 20.0
    """initial heading offset, uniform in +-start_heading_deg"""
    follower_jitter_m: float = 1.0
    """each follower's start offset from its slot, uniform in +-jitter per axis"""
    target_xy_m: float = 100.0
    """target offset, uniform in +-target_xy_m per axis"""
    sigma_xy_min_mps: float = -1.0
    """turbulence intensity range (Dryden sigma_u = sigma_v, m/s), uniform per episode;
    negative means the scenario's noise (no turbulence randomization)"""
    sigma_xy_max_mps: float = -1.0
    wind_max_mps: float = 0.0
    """a steady wind of uniform random direction and speed in [0, wind_max_mps] is added"""

    def __post_init__(self) -> None:
        for name in ("start_xy_m", "start_heading_deg", "follower_jitter_m", "target_xy_m",
                     "wind_max_mps"):
            _require(getattr(self, name) >= 0, f"randomization.{name}", "must be >= 0 (a range)")
        if self.sigma_xy_min_mps >= 0 or self.sigma_xy_max_mps >= 0:
            _require(
                0 <= self.sigma_xy_min_mps <= self.sigma_xy_max_mps,
                "randomization.sigma_xy_min_mps",
                "needs 0 <= randomization.sigma_xy_min_mps <= randomization.sigma_xy_max_mps "
                f"(or both negative to disable), got {self.sigma_xy_min_mps} and "
                f"{self.sigma_xy_max_mps}",
            )


@dataclass(frozen=True)
class RewardConfig:
    """Reward mode and the weights of the default (sound) mode, docs/design.md, "Rewards"."""

    mode: str = "default"
    """'default' (success best, crashes worst) or 'paper' (Eq. 9-16 as printed, corrected)"""
    progress_per_m: float = 0.01
    """default mode: reward per metre the leader closes on the target centre"""
    formation_weight: float = 0.02
    """default mode: per-step cost at the formation-error cap"""
    formation_scale_m: float = 10.0
    """default mode: formation error at which the per-step cost saturates"""
    formation_progress_per_m: float = 0.0
    """default mode: reward per metre the mean formation error shrinks (potential-based, so
    it telescopes; it gives a signal at any distance, which the capped cost does not: the
    change task's followers start 46-110 m from their column slots)"""
    success_bonus: float = 10.0
    crash_penalty: float = 50.0
    """default mode: collision, disconnection or obstacle hit"""
    paper_bonus: float = 10000.0
    paper_penalty: float = 10000.0

    def __post_init__(self) -> None:
        _require(self.mode in REWARD_MODES, "reward.mode",
                 f"must be one of {REWARD_MODES}, got {show(self.mode)}")
        for name in ("progress_per_m", "formation_weight", "formation_scale_m",
                     "formation_progress_per_m", "success_bonus", "crash_penalty",
                     "paper_bonus", "paper_penalty"):
            _require(getattr(self, name) >= 0, f"reward.{name}", "must be >= 0")
        _require(self.formation_scale_m > 0, "reward.formation_scale_m", "must be > 0")


@dataclass(frozen=True)
class Scenario:
    """One complete task configuration."""

    task: str = "keep"
    max_steps: int = 200
    model: ModelConfig = field(default_factory=ModelConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    obstacle: ObstacleConfig = field(default_factory=ObstacleConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        _require(self.task in TASKS, "task", f"must be one of {TASKS}, got {show(self.task)}")
        _require(self.max_steps >= 1, "max_steps", f"must be >= 1, got {self.max_steps}")
        m = self.model
        _require(m.v_min_mps <= self.formation.speed_mps <= m.v_max_mps, "formation.speed_mps",
                 f"must be within [model.v_min_mps, model.v_max_mps] = [{m.v_min_mps}, "
                 f"{m.v_max_mps}], got {self.formation.speed_mps}")
        if self.reward.mode == "default":
            self._check_reward_order()

    @property
    def noise(self) -> DisturbanceConfig:
        """The ``[disturbance]`` section under its old name (code written against it reads
        on)."""
        return self.disturbance

    def max_start_distance_m(self) -> float:
        """Largest leader-to-target distance the randomization can produce."""
        f, t, r = self.formation, self.target, self.randomization
        spread = (r.start_xy_m + r.target_xy_m) * math.sqrt(2) if r.enabled else 0.0
        return math.hypot(t.x_m - f.leader_x_m, t.y_m - f.leader_y_m) + spread

    def max_formation_error_m(self) -> tuple[float, float]:
        """Bounds on the mean formation error (at the start, and of any connected flight)."""
        f, r = self.formation, self.randomization
        bearing, length = f.goal_slots
        jitter = r.follower_jitter_m * math.sqrt(2) if r.enabled else 0.0
        start = sum(math.dist(_slot_xy(b0, l0), _slot_xy(b1, l1)) for b0, l0, b1, l1
                    in zip(f.slot_bearing_deg, f.slot_length_m, bearing, length, strict=True))
        # A connected swarm is a chain at most five links of d_com long.
        anywhere = (NUM_UAVS - 1) * self.comm.d_com_m + max(length)
        return start / len(length) + jitter, anywhere

    def _check_reward_order(self) -> None:
        # Worst flight without a crash versus the best flight that ends in one: the crash
        # penalty must outweigh all progress and formation reward an episode can collect.
        rw, m = self.reward, self.model
        max_travel = self.max_steps * m.dt_s * m.v_max_mps
        start_err, any_err = self.max_formation_error_m()
        bound = rw.progress_per_m * (self.max_start_distance_m() + max_travel)
        bound += rw.formation_weight * self.max_steps
        bound += rw.formation_progress_per_m * (start_err + any_err)
        _require(
            rw.crash_penalty > bound,
            "reward.crash_penalty",
            f"must exceed {bound:.2f} so that any crash is worse than any flight without one "
            "(raise it, or lower reward.progress_per_m / reward.formation_weight / "
            "reward.formation_progress_per_m)",
        )
        # A flight that times out may end with its formation tighter than a successful one.
        need = rw.formation_weight * self.max_steps + rw.formation_progress_per_m * any_err
        _require(
            rw.success_bonus > need,
            "reward.success_bonus",
            f"must exceed {need:.2f} (formation_weight * max_steps + "
            "formation_progress_per_m * the largest connected formation error) so that "
            "success is the best outcome",
        )


def _slot_xy(bearing_deg: float, length_m: float) -> tuple[float, float]:
    """A slot's offset from the leader, flight direction along x."""
    a = math.radians(bearing_deg)
    return length_m * math.cos(a), length_m * math.sin(a)

