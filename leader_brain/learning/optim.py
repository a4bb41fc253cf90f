"""The PPO family's optimizer step in few kernel calls: one Adam over every network, and one
gradient-norm clip that still clips each network on its own.

Summing the actor's and the critics' losses and calling ``backward`` once gives every
parameter the gradient it had from its own loss alone: the networks share no parameter (the
critics read the actor's normaliser, which holds buffers only). Adam works per parameter, so
one Adam with a parameter group per side (each with its own learning rate) steps exactly as
one Adam per side did. What a single ``clip_grad_norm_`` over everything would change is the
clip: it would scale the actor's gradient by the critics' norm. :class:`GroupedClip` keeps one
norm per network and does the work of the three clips in one pass (one ``_foreach_norm`` over
all gradients, one ``_foreach_mul_``), with the same maths as ``torch.nn.utils.clip_grad_norm_``
(the norm of the per-tensor norms, ``max_norm / (norm + 1e-6)`` clamped to 1).

Stable-Baselines3's ``PPO.train`` (``stable_baselines3/ppo/ppo.py``) and CleanRL's
``ppo_continuous_action.py`` also take one backward over the summed loss, but clip the actor
and the critic together with one global norm; ours keeps them apart, as the losses are.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

CLIP_EPS = 1e-6
"""added to the norm before dividing, as ``clip_grad_norm_`` does"""


def make_adam(groups: Sequence[tuple[list[torch.nn.Parameter], float]]) -> torch.optim.Adam:
    """One Adam (eps 1e-5) with a parameter group per ``(params, lr)``; the fused CPU kernel
    where torch has it (one call per step for every tensor), else the foreach one."""
    param_groups = [{"params": params, "lr": lr} for params, lr in groups]
    try:
        return torch.optim.Adam(param_groups, eps=1e-5, fused=True)
    except RuntimeError:  # a torch build without the fused CPU kernel
        return torch.optim.Adam(param_groups, eps=1e-5, foreach=True)


class GroupedClip:
    """Clip the gradient norm of each parameter list to ``max_norm``, all lists in one pass."""

    def __init__(self, groups: Sequence[Sequence[torch.nn.Parameter]], max_norm: float) -> None:
        self.params = [p for g in groups for p in g]
        self.bounds = []
        start = 0
        for g in groups:
            self.bounds.append((start, start + len(g)))
            start += len(g)
        self.max_norm = max_norm

    @torch.no_grad()
    def __call__(self) -> torch.Tensor:
        """Scale the gradients in place; returns each group's norm before clipping."""
        grads = [p.grad for p in self.params if p.grad is not None]
        if len(grads) != len(self.params):
            raise RuntimeError("every clipped parameter needs a gradient (call backward first)")
        per_tensor = torch.stack(torch._foreach_norm(grads))
        norms = torch.stack([torch.linalg.vector_norm(per_tensor[a:b]) for a, b in self.bounds])
        coef = (self.max_norm / (norms + CLIP_EPS)).clamp(max=1.0)
        # One multiply per group by its 0-d factor (no list of per-tensor factors to build).
        for i, (a, b) in enumerate(self.bounds):
            torch._foreach_mul_(grads[a:b], coef[i])
        return norms
