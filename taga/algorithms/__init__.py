"""TAGA training algorithms: TagaPPO, AMP (discriminator, reference motion), CMoE contrastive loss, gaze boundary
loss and the G1 mirror for symmetry augmentation. Sees only tensors and rsl-rl interfaces (no MuJoCo).

The default reference set lives in taga.algorithms.reference_motion (``python -m taga.algorithms.reference_motion``
regenerates taga/resources/motions)."""

from taga.algorithms.amp import AmpCfg, AmpDiscriminator, ReplayBuffer, lsgan_style_reward
from taga.algorithms.cmoe import CmoeCfg, CmoeHead, TerrainEncoder, cmoe_contrastive_loss, sinkhorn_knopp
from taga.algorithms.motion import (
    MotionClip,
    MotionFormatError,
    MotionLibrary,
    load_lafan_csv,
    load_motion,
    load_motion_npz,
    write_lafan_csv,
)
from taga.algorithms.roi_loss import ROI_MARGIN, roi_boundary_loss
from taga.algorithms.symmetry import SYMMETRY_FUNC, g1_data_augmentation, symmetry_cfg
from taga.algorithms.taga_ppo import TagaPPO

__all__ = [
    "AmpCfg", "AmpDiscriminator", "ReplayBuffer", "lsgan_style_reward",
    "CmoeCfg", "CmoeHead", "TerrainEncoder", "cmoe_contrastive_loss", "sinkhorn_knopp",
    "MotionClip", "MotionFormatError", "MotionLibrary", "load_lafan_csv", "load_motion", "load_motion_npz",
    "write_lafan_csv",
    "ROI_MARGIN", "roi_boundary_loss",
    "SYMMETRY_FUNC", "g1_data_augmentation", "symmetry_cfg",
    "TagaPPO",
]
