"""The learning algorithms' hyperparameters as frozen dataclasses, without torch.

The CLI builds ``swarm train --help`` from these (their field docs become the help text), so
this module imports only the standard library and the controller names (the runtime's, and
the firmware's for the decentralized rows).
"""

from __future__ import annotations

import ast
import inspect
from dataclasses import dataclass

from follower_firmware.residual import DEC_BASELINES, ResidualSettings
from leader_brain.runtime.controllers import CONTROLLERS

MA_ALGOS = ("ppo-exp-dec", "ippo")
"""six learning UAVs (``leader_brain.learning.mappo``): a centralized critic, or local ones"""
PPO_ALGOS = ("ppo-exp", "ppo-clip", "ppo-kl", *MA_ALGOS)
SB3_ALGOS = ("td3", "ddpg")
ALGOS = (*PPO_ALGOS, *SB3_ALGOS)
ARCHS = ("mlp", "structured")
"""actor networks: flat MLP, or a leader head plus one head shared by the followers"""


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal after each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for prev, node in zip(body, body[1:], strict=False):
        if (isinstance(prev, ast.AnnAssign) and isinstance(prev.target, ast.Name)
                and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            docs[prev.target.id] = node.value.value.strip()
    return docs


@dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of the PPO family (defaults: the shipped PPO-Exp recipe)."""

    algo: str = "ppo-exp"
    """one of ppo-exp, ppo-clip, ppo-kl, ppo-exp-dec (six UAV actors, a centralized critic),
    ippo (six UAV actors, local critics)"""
    num_envs: int = 64
    """parallel episodes in the native vector env"""
    n_steps: int = 32
    """decision steps per env per rollout (rollout = num_envs * n_steps transitions)"""
    epochs: int = 10
    """passes over each rollout"""
    minibatch_size: int = 512
    """transitions per gradient step"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    lr_actor: float = 1e-3
    """Adam learning rate of the actor"""
    lr_critic: float = 1e-3
    """Adam learning rate of the critic(s)"""
    arch: str = "structured"
    """actor network: 'mlp' (flat) or 'structured' (leader head + shared follower head)"""
    hidden: tuple[int, ...] = (64, 64)
    """hidden layer sizes of the actor heads and the critics"""
    log_std_init: float = -1.0
    """initial log standard deviation of the Gaussian policy"""
    eps_init: float = 0.1
    """initial clip epsilon (paper: 0.1); the fixed epsilon of ppo-clip"""
    eps_min: float = 0.05
    """ppo-exp: lower clamp of epsilon (the rule drifts down to it; paper: settled near 0.05)"""
    eps_max: float = 0.3
    """ppo-exp: upper clamp of epsilon"""
    eps_adapt: bool = True
    """ppo-exp: adapt epsilon after each rollout (false makes it ppo-clip plus a critic)"""
    target_kl: float = 0.01
    """ppo-kl: target KL divergence per update"""
    kl_beta_init: float = 1.0
    """ppo-kl: initial KL penalty coefficient"""
    value_clip: float = 0.0
    """clip range of the value update (0 = no value clipping); separate from epsilon"""
    entropy_coef: float = 0.0
    """entropy bonus weight"""
    max_grad_norm: float = 0.5
    """global gradient-norm clip, per network"""
    reward_scale: float = 0.1
    """rewards (both streams) are multiplied by this for learning; logs stay unscaled"""
    lr_anneal: bool = False
    """decay both learning rates linearly to 0 over the run's --steps (steadies the end)"""
    curriculum_start: float = 1.0
    """disturbance curriculum: the training air's turbulence and white heading/roll noise
    at the first rollout, as a fraction of the scenario's (1 = none; the steady wind is
    kept); validation always flies the full scenario"""
    curriculum_steps: int = 0
    """env steps over which that fraction rises linearly from curriculum_start to 1 (0 with
    curriculum_start 1: no curriculum)"""
    residual: str = ""
    """'' (the policy flies alone) or a controller name: the policy's action is added to that
    controller's, scaled by residual_scale (leader_brain.runtime.pilot); ppo-exp-dec and ippo
    take 'slot' only, each UAV's own slot command (leader_brain.runtime.dec_baseline)"""
    residual_scale: float = 0.3
    """with residual: the policy's share of the action limits"""
    residual_leader: bool = True
    """with residual: the policy corrects the leader too (false: the followers only)"""
    shared_actor: bool = True
    """ppo-exp-dec, ippo: one actor for the six UAVs, told apart by an agent id (false: six
    separate actors)"""
    value_norm: bool = True
    """ppo-exp-dec, ippo: learn the critics on normalized returns (MAPPO's value
    normalization)"""

    def __post_init__(self) -> None:
        def need(cond: bool, name: str, msg: str) -> None:
            if not cond:
                raise ValueError(f"{name}: {msg}")

        need(self.algo in PPO_ALGOS, "algo", f"must be one of {PPO_ALGOS}, got {self.algo!r}")
        need(self.arch in ARCHS, "arch", f"must be one of {ARCHS}, got {self.arch!r}")
        for name in ("num_envs", "n_steps", "epochs", "minibatch_size"):
            need(getattr(self, name) >= 1, name, f"must be >= 1, got {getattr(self, name)}")
        need(self.minibatch_size <= self.num_envs * self.n_steps, "minibatch_size",
             f"must be <= num_envs * n_steps = {self.num_envs * self.n_steps}")
        need(0 < self.gamma <= 1, "gamma", "must be in (0, 1]")
        need(0 <= self.gae_lambda <= 1, "gae_lambda", "must be in [0, 1]")
        need(self.lr_actor > 0 and self.lr_critic > 0, "lr_actor", "learning rates must be > 0")
        need(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), "hidden",
             "needs at least one layer, each >= 1")
        need(0 < self.eps_min <= self.eps_init <= self.eps_max < 1, "eps_init",
             "needs 0 < eps_min <= eps_init <= eps_max < 1")
        need(self.target_kl > 0 and self.kl_beta_init > 0, "target_kl",
             "target_kl and kl_beta_init must be > 0")
        need(self.value_clip >= 0, "value_clip", "must be >= 0 (0 disables)")
        need(self.entropy_coef >= 0, "entropy_coef", "must be >= 0")
        need(self.max_grad_norm > 0, "max_grad_norm", "must be > 0")
        need(self.reward_scale > 0, "reward_scale", "must be > 0")
        need(self.residual in ("", *CONTROLLERS), "residual",
             f"must be '' or one of {CONTROLLERS}, got {self.residual!r}")
        need(0 < self.residual_scale <= 1, "residual_scale", "must be in (0, 1]")
        need(self.algo not in MA_ALGOS or self.residual in ("", *DEC_BASELINES), "residual",
             f"{self.algo} corrects each UAV's own slot command, which it computes from its "
             f"own table; residual must be '' or one of {DEC_BASELINES}, got "
             f"{self.residual!r}")
        need(0 <= self.curriculum_start <= 1, "curriculum_start",
             f"must be in [0, 1], got {self.curriculum_start}")
        need(self.curriculum_steps >= 0, "curriculum_steps",
             f"must be >= 0, got {self.curriculum_steps}")
        need(self.curriculum_start == 1 or self.curriculum_steps > 0, "curriculum_steps",
             "must be > 0 when curriculum_start < 1 (the steps to reach the full disturbance)")
        need(self.curriculum_start == 1 or self.algo not in MA_ALGOS, "curriculum_start",
             f"the disturbance curriculum is not supported by {self.algo}; leave it at 1")

    @property
    def rollout_size(self) -> int:
        """Transitions per rollout."""
        return self.num_envs * self.n_steps

    def residual_settings(self) -> ResidualSettings:
        """``residual``, ``residual_scale`` and ``residual_leader`` as keywords (of the envs,
        ``evaluate_dec`` and the policy file), as ``DecPolicy.residual_settings`` reads them
        back from one."""
        return {"residual": self.residual, "residual_scale": self.residual_scale,
                "residual_leader": self.residual_leader}

    def disturbance_fraction(self, update: int) -> float:
        """The curriculum's disturbance fraction for the rollout of update ``update`` (0 is
        the first): a function of the update index alone, so a resumed run repeats it."""
        if self.curriculum_start == 1:
            return 1.0
        done = min(update * self.rollout_size / self.curriculum_steps, 1.0)
        return self.curriculum_start + (1.0 - self.curriculum_start) * done


@dataclass(frozen=True)
class SB3Config:
    """Hyperparameters passed to Stable-Baselines3 TD3/DDPG."""

    num_envs: int = 8
    """parallel episodes in the native vector env"""
    learning_rate: float = 1e-3
    """Adam learning rate of actor and critic"""
    buffer_size: int = 300_000
    """replay buffer transitions"""
    batch_size: int = 256
    """transitions per gradient step"""
    learning_starts: int = 5_000
    """env steps of random actions before learning"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target-network soft update rate"""
    gradient_steps: int = 2
    """gradient steps per vector step (one step of every env)"""
    action_noise_std: float = 0.1
    """Gaussian exploration noise, in normalized action units"""
    hidden: tuple[int, ...] = (64, 64)
    """hidden layer sizes of actor and critic (tanh)"""
    reward_scale: float = 0.1
    """rewards are multiplied by this for learning; logs stay unscaled"""
    log_every: int = 2048
    """env steps between metrics rows (one 'update' in metrics.csv)"""

    def __post_init__(self) -> None:
        for name in ("num_envs", "buffer_size", "batch_size", "gradient_steps", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"sb3.{name}: must be >= 1, got {getattr(self, name)}")
        if not (self.learning_rate > 0 and 0 < self.gamma <= 1 and 0 < self.tau <= 1):
            raise ValueError("sb3: learning_rate > 0, 0 < gamma <= 1 and 0 < tau <= 1 needed")
        if self.action_noise_std < 0 or self.reward_scale <= 0 or self.learning_starts < 0:
            raise ValueError("sb3: action_noise_std >= 0, reward_scale > 0, learning_starts >= 0")
