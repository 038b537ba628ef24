"""An rsl-rl MLP over observation groups of any shape: each group is flattened, then concatenated.

rsl-rl's ``MLPModel`` takes 1D groups only. ``ScanMLPModel`` is the same model (same normaliser, MLP and
distribution, same state-dict layout) that also reads the (3, 21, 21) height scan as 1323 inputs, the classic
height-scan policy of legged locomotion. The ``g1_mlp_scan`` task uses it for a seeing MLP teacher: an actor that
reads the whole scan at MLP cost, whose walk over the terrain can be distilled into the TAGA actor
(scripts/distill_teacher.py). Not a network of the paper.

Export: ``as_jit`` / ``as_onnx`` are rsl-rl's, whose input is the flattened, concatenated observation vector (the
groups in ``obs_groups`` order, each flattened row-major).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import HiddenState


class ScanMLPModel(MLPModel):
    """``MLPModel`` whose observation groups may have any trailing shape (flattened row-major)."""

    def _flat_obs(self, obs: TensorDict) -> torch.Tensor:
        return torch.cat([obs[g].flatten(1) for g in self.obs_groups], dim=-1)

    def get_latent(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None
    ) -> torch.Tensor:
        return self.obs_normalizer(self._flat_obs(obs))

    def update_normalization(self, obs: TensorDict) -> None:
        if self.obs_normalization:
            self.obs_normalizer.update(self._flat_obs(obs))  # type: ignore[operator]

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        groups = list(obs_groups[obs_set])
        missing = [g for g in groups if g not in obs.keys()]
        if missing:
            raise ValueError(f"observation groups {missing} of set '{obs_set}' are not in the env's {sorted(obs.keys())}")
        self._group_sizes = [int(obs[g][0].numel()) for g in groups]
        return groups, sum(self._group_sizes)

    def group_slices(self) -> dict[str, slice]:
        """Columns of each group in the flattened input (warm starts that widen a blind model use them)."""
        out, start = {}, 0
        for g, n in zip(self.obs_groups, self._group_sizes):
            out[g] = slice(start, start + n)
            start += n
        return out
