"""The learning-rate schedule of TagaPPO, and the KL / learning-rate trace every update logs.

rsl-rl adapts the learning rate once per *mini-batch*, from the KL between the rollout's action distribution and
the current one. That KL accumulates over the update: once the first mini-batches have moved the policy past
2 x desired_kl, every later mini-batch divides the rate by 1.5, whatever the rate was, so at CPU batch sizes the
rate falls to its 1e-5 floor inside every update and most mini-batches step at the floor (measured on g1_mlp,
docs/results.md). ``kl_adapt="update"`` keeps one rate for a whole update, stops the update early once a
mini-batch's KL exceeds KL_STOP x desired_kl (that mini-batch is not stepped), and adapts the rate once after it
from the last KL measured, with rsl-rl's rule and bounds.

Each update logs ``kl_first`` (the first mini-batch, before any gradient step: 0 when the rollout data is right),
``kl_mean``, ``kl_max``, ``kl_last`` and the rate's range over the update (``lr_min``, ``lr_max``).
"""

from __future__ import annotations

import torch

KL_ADAPT_MODES = ("minibatch", "update")
KL_STOP = 2.0
"""``kl_adapt="update"``: an update stops when a mini-batch's KL exceeds this times desired_kl (rsl-rl's threshold
for lowering the rate)."""


def adapted_lr(lr: float, kl_mean: float, desired_kl: float) -> float:
    """rsl-rl's adaptive rule: divide by 1.5 above 2 x desired_kl, multiply by 1.5 below half of it (1e-5..1e-2)."""
    if kl_mean > desired_kl * 2.0:
        return max(1e-5, lr / 1.5)
    if desired_kl / 2.0 > kl_mean > 0.0:
        return min(1e-2, lr * 1.5)
    return lr


class KlTrace:
    """Collects the KL of every mini-batch and the learning rate each one stepped with."""

    def __init__(self) -> None:
        self.kls: list[torch.Tensor] = []
        self.lrs: list[float] = []

    def record(self, kl_mean: torch.Tensor, lr: float) -> None:
        self.kls.append(kl_mean.detach().float().reshape(()))
        self.lrs.append(float(lr))

    def summary(self) -> dict[str, float]:
        """The update's KL and rate statistics; clears the trace."""
        if not self.kls:
            return {}
        kl = torch.stack(self.kls)
        out = {"kl_first": float(kl[0]), "kl_mean": float(kl.mean()), "kl_max": float(kl.max()), "kl_last": float(kl[-1]),
               "lr_min": min(self.lrs), "lr_max": max(self.lrs)}
        self.kls, self.lrs = [], []
        return out
