"""Torch networks of the PPO family: observation normalizer, Gaussian actor, critics.

The actor maps a normalized observation ``(N, OBS_DIM)`` to the mean of a Gaussian over the
normalized action ``(N, 12)`` (six UAVs times ``(a_v, alpha_phi)`` in [-1, 1]; the env scales
to physical units). Two architectures (docs/design.md, "The algorithm"):

* ``mlp``: one flat MLP on the whole observation.
* ``structured``: a leader head on the whole observation plus one head shared by the five
  followers, each seeing the leader features, its own features and a one-hot of its index.
  Weight sharing lets every follower's experience train the same head.

Every tensor a deployed policy needs is exported by :func:`actor_arrays`, and
``leader_brain.runtime.policy`` replays the same forward pass in numpy.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from follower_firmware.swarm import NUM_FOLLOWERS
from leader_brain.learning.config import ARCHS
from leader_brain.runtime.observation import FOLLOWER_FEATURES, LEADER_FEATURES, OBS_DIM
from leader_brain.runtime.policy import NORM_CLIP, NORM_EPS

ACT_DIM = 2 * (NUM_FOLLOWERS + 1)


class RunningNorm(nn.Module):
    """Running mean/variance of observations (parallel Welford); saved with the weights."""

    # the registered buffers, declared for the type checker (Module.__getattr__ is untyped)
    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def update(self, batch: np.ndarray) -> None:
        """Fold a batch ``(B, dim)`` of raw observations into the statistics."""
        x = torch.as_tensor(batch, dtype=torch.float64)
        b_mean, b_var, b_n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_n
        m2 = self.var * self.count + b_var * b_n + delta.square() * self.count * b_n / total
        self.mean.copy_(self.mean + delta * b_n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalize and clip to +-NORM_CLIP."""
        z = (obs - self.mean.float()) / torch.sqrt(self.var.float() + NORM_EPS)
        return z.clamp(-NORM_CLIP, NORM_CLIP)


def mlp(sizes: list[int]) -> nn.Sequential:
    """Tanh MLP; orthogonal init as in common PPO practice (the last layer is re-scaled)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        nn.init.orthogonal_(lin.weight, gain=np.sqrt(2))
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def _scale_last(net: nn.Sequential, gain: float) -> None:
    last = [m for m in net if isinstance(m, nn.Linear)][-1]
    nn.init.orthogonal_(last.weight, gain=gain)


def follower_inputs(obs: torch.Tensor) -> torch.Tensor:
    """``(N, 5, LEADER+FOLLOWER+5)``: leader features, own features, one-hot index."""
    n = obs.shape[0]
    leader = obs[:, :LEADER_FEATURES].unsqueeze(1).expand(n, NUM_FOLLOWERS, LEADER_FEATURES)
    own = obs[:, LEADER_FEATURES:].reshape(n, NUM_FOLLOWERS, FOLLOWER_FEATURES)
    onehot = torch.eye(NUM_FOLLOWERS, dtype=obs.dtype).expand(n, NUM_FOLLOWERS, NUM_FOLLOWERS)
    return torch.cat([leader, own, onehot], dim=-1)


class GaussianActor(nn.Module):
    """Gaussian policy with a state-independent log standard deviation."""

    def __init__(self, arch: str, hidden: tuple[int, ...], log_std_init: float) -> None:
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"arch must be one of {ARCHS}, got {arch!r}")
        self.arch = arch
        self.norm = RunningNorm(OBS_DIM)
        if arch == "mlp":
            self.body = mlp([OBS_DIM, *hidden, ACT_DIM])
            _scale_last(self.body, 0.01)
        else:
            fin = LEADER_FEATURES + FOLLOWER_FEATURES + NUM_FOLLOWERS
            self.leader = mlp([OBS_DIM, *hidden, 2])
            self.follower = mlp([fin, *hidden, 2])
            _scale_last(self.leader, 0.01)
            _scale_last(self.follower, 0.01)
        self.log_std = nn.Parameter(torch.full((ACT_DIM,), float(log_std_init)))

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean normalized action ``(N, 12)`` for raw observations."""
        return self.head(self.norm(obs))

    def head(self, z: torch.Tensor) -> torch.Tensor:
        """Mean normalized action ``(N, 12)`` for observations already normalized by
        :attr:`norm` (a PPO update normalizes its rollout once, not per minibatch)."""
        if self.arch == "mlp":
            out: torch.Tensor = self.body(z)
            return out
        lead = self.leader(z)
        fol = self.follower(follower_inputs(z)).reshape(z.shape[0], 2 * NUM_FOLLOWERS)
        return torch.cat([lead, fol], dim=-1)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution (independent per component)."""
        return torch.distributions.Normal(self.mean(obs), self.log_std.exp())

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The deployed action: the mean clipped to [-1, 1]."""
        return self.mean(obs).clamp(-1.0, 1.0)


class Critic(nn.Module):
    """State-value MLP on normalized observations (the actor's normalizer is passed in)."""

    def __init__(self, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.body = mlp([OBS_DIM, *hidden, 1])
        _scale_last(self.body, 1.0)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Value ``(N,)`` of normalized observations."""
        value: torch.Tensor = self.body(z).squeeze(-1)
        return value


def actor_arrays(actor: GaussianActor) -> dict[str, np.ndarray]:
    """Every array the numpy runtime needs, keyed ``<head>.<i>.{w,b}`` plus normalizer."""
    out: dict[str, np.ndarray] = {
        "norm.mean": actor.norm.mean.float().numpy().copy(),
        "norm.var": actor.norm.var.float().numpy().copy(),
        "log_std": actor.log_std.detach().numpy().copy(),
    }
    heads = {"body": actor.body} if actor.arch == "mlp" else {
        "leader": actor.leader, "follower": actor.follower}
    for name, net in heads.items():
        linears = [m for m in net if isinstance(m, nn.Linear)]
        for i, lin in enumerate(linears):
            out[f"{name}.{i}.w"] = lin.weight.detach().numpy().copy()
            out[f"{name}.{i}.b"] = lin.bias.detach().numpy().copy()
    return out


def actor_from_arrays(arrays: dict[str, np.ndarray], arch: str) -> GaussianActor:
    """The torch actor holding ``arrays`` (the inverse of :func:`actor_arrays`)."""
    head = "body" if arch == "mlp" else "leader"
    n = sum(1 for k in arrays if k.startswith(f"{head}.") and k.endswith(".w"))
    hidden = tuple(int(arrays[f"{head}.{i}.w"].shape[0]) for i in range(n - 1))
    actor = GaussianActor(arch, hidden, 0.0)
    with torch.no_grad():
        actor.norm.mean.copy_(torch.as_tensor(np.asarray(arrays["norm.mean"], np.float64)))
        actor.norm.var.copy_(torch.as_tensor(np.asarray(arrays["norm.var"], np.float64)))
        if "log_std" in arrays:
            actor.log_std.copy_(torch.as_tensor(np.asarray(arrays["log_std"], np.float32)))
        heads = {"body": actor.body} if arch == "mlp" else {
            "leader": actor.leader, "follower": actor.follower}
        for name, net in heads.items():
            for i, lin in enumerate(m for m in net if isinstance(m, nn.Linear)):
                lin.weight.copy_(torch.as_tensor(np.asarray(arrays[f"{name}.{i}.w"], np.float32)))
                lin.bias.copy_(torch.as_tensor(np.asarray(arrays[f"{name}.{i}.b"], np.float32)))
    return actor
