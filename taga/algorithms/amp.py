"""Adversarial motion prior (paper Sec. 4 and Appendix C.2): discriminator, policy replay buffer, style reward.

Least-squares discriminator of Peng et al. 2021 (AMP), over transition pairs (s_t, s_{t+1}) of AMP descriptors
(taga.common.amp, 68 values per frame, 136 per pair):

    L_D = E_ref[(D - 1)^2] + E_pol[(D + 1)^2] + (w_gp / 2) E_ref[ ||grad_x D(x)||^2 ]
    r_AMP = max(0, 1 - 0.25 (D - 1)^2)   in [0, 1]

x is the normalised pair (the penalty is taken with respect to the discriminator's normalised input).
Why least squares and not BCE + R1: see docs/objectives.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
from rsl_rl.modules import EmpiricalNormalization
from rsl_rl.utils import resolve_nn_activation

from taga.common.config import DictConfig
from taga.common.amp import AMP_DIM


@dataclass(kw_only=True)
class AmpCfg(DictConfig):
    """Configuration of the AMP style reward (``amp_cfg`` of TagaPPO; ``None`` there is the --no-amp variant)."""

    config_name = "amp_cfg"

    reward_coef: float = 0.04
    """eta: r~ = r_env + eta * r_AMP per policy step. The env scales its reward weights by dt = 0.02 s, so 0.04 is
    a weight of 2.0 in the units of the paper's reward table (the paper leaves eta open)."""

    walk_gate: float | None = 0.5
    """Style-reward gate: the reward is r_env + eta g r_AMP with g = min(1, rho / walk_gate), rho the distance the
    ended episodes walked over the distance their commands asked for (sums over a rollout, smoothed by
    walk_gate_momentum). g starts at 0, so the style term counts only once the policy walks; 0.5 matches the
    curriculum's demotion rule (walked < half the commanded distance). None: g = 1 always, the paper's fixed eta.
    A departure from the paper (docs/paper_map.md): at the full eta from the start, with the default set's
    standing clip rated as expert motion, the policy stood still for 451 iterations and walked within 250 once
    the style reward was off (docs/results.md, "TAGA over the terrains" 2c)."""

    walk_gate_momentum: float = 0.9
    """Exponential smoothing of the gate across rollouts: g <- m g + (1 - m) min(1, rho / walk_gate)."""

    motion_dir: str | None = None
    """Reference motion: a directory of .csv / .npz clips or one file; None uses the default generated gait set."""

    default_stand_clip: bool = False
    """With motion_dir None: also use the default set's 4 s standing clip (else its three walking clips only). Off:
    the discriminator rated the standing clip 0.998, as high as walking, and a policy that stood while commanded to
    walk earned the full style reward; in a grid run from a walking policy the style reward rose 0.18 -> 0.62 while
    the policy slid back to standing (docs/results.md, "TAGA over the terrains" 2c, 2e). Zero commands are still
    rewarded for standing by the tracking terms."""

    csv_fps: float = 30.0
    """Frame rate of LAFAN1-retarget CSV files (the format stores none)."""

    obs_group: str = "amp"
    """Observation group holding the (B, 68) AMP descriptor of the current state."""

    hidden_dims: tuple[int, ...] = (512, 256)
    """Hidden layer widths of the discriminator MLP."""

    activation: str = "relu"
    """Activation of the discriminator MLP (an rsl-rl activation name)."""

    learning_rate: float = 1e-4
    """Learning rate of the discriminator's own Adam optimiser."""

    weight_decay: float = 1e-4
    """L2 weight decay of the discriminator's hidden layers."""

    logit_weight_decay: float = 1e-2
    """L2 weight decay of the discriminator's output (logit) layer, larger to keep D from saturating."""

    grad_penalty_coef: float = 10.0
    """w_gp, weight of the gradient penalty on reference samples (the loss uses w_gp / 2)."""

    replay_buffer_size: int = 200_000
    """Capacity (transition pairs) of the circular replay buffer of policy transitions."""

    batch_size: int | None = None
    """Policy pairs (and as many reference pairs) per discriminator step; None uses the PPO mini-batch size."""

    mask_static_entries: bool = True
    """Hide from the discriminator every descriptor entry the reference set never moves (std below
    static_entry_std over all its frames). A reference that keeps, say, hip roll at exactly 0 (the default
    sagittal gait set) would otherwise let the discriminator separate any policy with nonzero hip roll
    at once and saturate; with motion capture clips that animate every joint nothing is hidden."""

    static_entry_std: float = 1e-4
    """Standard deviation below which a reference descriptor entry counts as static."""

    input_noise_std: float = 1.0
    """Instance noise: std of Gaussian noise added to the normalised (masked) discriminator inputs, reference
    and policy alike, during discriminator training only (the style reward reads clean inputs). It makes the
    two distributions overlap while the policy's motion is still far from the reference, so D cannot saturate;
    0 turns it off. Measured on the replay data of a 300-iteration CPU run (docs/objectives.md): sigma 0 / 0.5 /
    1 / 2 gave policy-side accuracy 0.999 / 0.991 / 0.943 / 0.596 and style rewards 0.05 / 0.26 / 0.45 / 0.71
    (std 0.10 / 0.20 / 0.21 / 0.12): 1.0 keeps the most spread in the reward."""


def lsgan_style_reward(d: torch.Tensor) -> torch.Tensor:
    """r_AMP = max(0, 1 - 0.25 (d - 1)^2) of discriminator outputs d: 1 at d = 1 (reference-like), 0 for d <= -1."""
    return torch.clamp(1.0 - 0.25 * (d - 1.0).square(), min=0.0)


class AmpDiscriminator(nn.Module):
    """D(s_t, s_{t+1}): MLP over a normalised pair of AMP descriptor frames; one scalar per pair."""

    def __init__(
        self,
        frame_dim: int = AMP_DIM,
        hidden_dims: tuple[int, ...] | list[int] = (512, 256),
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.frame_dim = frame_dim
        self.input_dim = 2 * frame_dim
        # One running normaliser per descriptor entry, shared by both frames of the pair.
        self.normalizer = EmpiricalNormalization(frame_dim)
        # Entries the discriminator sees (1) or that are hidden from it (0); see AmpCfg.mask_static_entries.
        self.register_buffer("input_mask", torch.ones(frame_dim))
        layers: list[nn.Module] = []
        in_dim = self.input_dim
        for dim in hidden_dims:
            layers += [nn.Linear(in_dim, dim), resolve_nn_activation(activation)]
            in_dim = dim
        self.trunk = nn.Sequential(*layers)
        self.logit = nn.Linear(in_dim, 1)

    def _check(self, pairs: torch.Tensor) -> None:
        if pairs.dim() != 2 or pairs.shape[-1] != self.input_dim:
            raise ValueError(f"AMP pairs must be (N, {self.input_dim}), got {tuple(pairs.shape)}")

    def normalize(self, pairs: torch.Tensor) -> torch.Tensor:
        """(N, 2 F) raw pairs -> normalised pairs (each frame by the same per-entry statistics)."""
        self._check(pairs)
        n = pairs.shape[0]
        x = self.normalizer(pairs.reshape(2 * n, self.frame_dim)) * self.input_mask
        return x.reshape(n, self.input_dim)

    def set_input_mask(self, mask: torch.Tensor) -> None:
        """(frame_dim,) 0/1 mask of the descriptor entries the discriminator may read."""
        if mask.shape != (self.frame_dim,):
            raise ValueError(f"input mask must be ({self.frame_dim},), got {tuple(mask.shape)}")
        self.input_mask.copy_(mask.to(self.input_mask))

    def forward_normalized(self, x: torch.Tensor) -> torch.Tensor:
        """D of already normalised pairs, (N,)."""
        return self.logit(self.trunk(x)).squeeze(-1)

    def forward(self, pairs: torch.Tensor) -> torch.Tensor:
        """D of raw (N, 2 F) pairs, (N,)."""
        return self.forward_normalized(self.normalize(pairs))

    @torch.no_grad()
    def style_reward(self, pairs: torch.Tensor) -> torch.Tensor:
        """r_AMP of raw pairs, (N,) in [0, 1], without gradient."""
        return lsgan_style_reward(self.forward(pairs))

    def update_normalization(self, pairs: torch.Tensor) -> None:
        """Fold a batch of raw pairs into the input statistics (a no-op in eval mode)."""
        self._check(pairs)
        self.normalizer.update(pairs.reshape(-1, self.frame_dim))

    def param_groups(self, weight_decay: float, logit_weight_decay: float) -> list[dict]:
        """Optimiser parameter groups: hidden layers and the logit layer with their own weight decay."""
        return [
            {"params": list(self.trunk.parameters()), "weight_decay": weight_decay},
            {"params": list(self.logit.parameters()), "weight_decay": logit_weight_decay},
        ]

    def loss(
        self, reference: torch.Tensor, policy: torch.Tensor, grad_penalty_coef: float, input_noise_std: float = 0.0
    ) -> dict[str, torch.Tensor]:
        """Least-squares discriminator loss on raw reference and policy pairs.

        Returns a dict: ``loss`` (total, with gradient), ``disc`` (the two least-squares terms), ``grad_pen``
        (E_ref ||grad D||^2, before the w_gp / 2 weight), ``acc_expert`` (share of reference pairs with D > 0) and
        ``acc_policy`` (share of policy pairs with D < 0).
        """
        x_ref = self.normalize(reference).detach()
        x_pol = self.normalize(policy)
        if input_noise_std > 0:
            mask = torch.cat((self.input_mask, self.input_mask))
            x_ref = x_ref + input_noise_std * torch.randn_like(x_ref) * mask
            x_pol = x_pol + input_noise_std * torch.randn_like(x_pol) * mask
        x_ref.requires_grad_(True)
        d_ref = self.forward_normalized(x_ref)
        d_pol = self.forward_normalized(x_pol)
        disc = (d_ref - 1.0).square().mean() + (d_pol + 1.0).square().mean()
        (grad,) = torch.autograd.grad(d_ref.sum(), x_ref, create_graph=True)
        grad_pen = grad.square().sum(dim=-1).mean()
        with torch.no_grad():
            # Accuracy of D as the style reward sees it: on the clean inputs.
            c_ref, c_pol = (self(reference), self(policy)) if input_noise_std > 0 else (d_ref, d_pol)
            acc_expert = (c_ref > 0).float().mean()
            acc_policy = (c_pol < 0).float().mean()
        return {
            "loss": disc + 0.5 * grad_penalty_coef * grad_pen,
            "disc": disc,
            "grad_pen": grad_pen,
            "acc_expert": acc_expert,
            "acc_policy": acc_policy,
        }


class ReplayBuffer:
    """Fixed-capacity circular buffer of policy transition pairs (torch, on one device)."""

    def __init__(self, capacity: int, dim: int, device: str | torch.device = "cpu") -> None:
        if capacity < 1:
            raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.dim = dim
        self.device = torch.device(device)
        self.data = torch.zeros(self.capacity, dim, device=self.device)
        self.ptr = 0
        """Row the next push writes first."""
        self.size = 0
        """Rows filled so far (at most capacity)."""

    def __len__(self) -> int:
        return self.size

    def push(self, rows: torch.Tensor) -> None:
        """Append (n, dim) rows, overwriting the oldest once full."""
        if rows.dim() != 2 or rows.shape[1] != self.dim:
            raise ValueError(f"replay rows must be (n, {self.dim}), got {tuple(rows.shape)}")
        rows = rows[-self.capacity :].to(self.device)
        n = rows.shape[0]
        idx = (self.ptr + torch.arange(n, device=self.device)) % self.capacity
        self.data[idx] = rows
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n rows drawn uniformly (with replacement) from the filled part."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        gen_device = generator.device if generator is not None else self.device
        idx = torch.randint(0, self.size, (n,), generator=generator, device=gen_device).to(self.device)
        return self.data[idx]

    def last(self, n: int) -> torch.Tensor:
        """The n most recently pushed rows, oldest first."""
        n = min(n, self.size)
        idx = (self.ptr - n + torch.arange(n, device=self.device)) % self.capacity
        return self.data[idx]
