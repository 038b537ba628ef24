"""Size and wiring configuration of the TAGA actor and critic.

Every number the paper fixes (embedding width 128, crop size K = 11, scan size M = 21, N_e = 5 experts) lives in
exactly one named field below; the remaining sizes are our own choices, picked so that a PPO update runs in a few
seconds on a 2-core CPU (see docs/network.md for the measured cost).

The rsl-rl runner builds the models as ``cls(obs, obs_groups, obs_set, output_dim, **cfg)``; the keyword arguments
in ``cfg`` are the field names of these dataclasses (plus ``distribution_cfg``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from taga.common.layout import SCAN_SIZE

VARIANTS = ("taga", "fullscan", "inactive_gaze", "hs_only")
"""Actor variants of the paper's Table 1 (TAGA-NoAMP uses the default "taga" network)."""


@dataclass
class TagaConfig:
    """Configuration of :class:`taga.modules.actor.TagaActor`."""

    variant: str = "taga"
    """One of ``VARIANTS``: "taga" (active gaze, depth + scan), "fullscan" (no gaze, attention over all M*M scan
    points), "inactive_gaze" (crop at the fixed ``fixed_roi``), "hs_only" (no depth; gaze and query from e_p only)."""

    proprio_group: str = "proprio"
    """Name of the observation group holding the (B, 480) proprioceptive history."""

    depth_group: str = "depth"
    """Name of the observation group holding the (B, 1, H, W) depth image (not read by "hs_only")."""

    scan_group: str = "height_scan"
    """Name of the observation group holding the (B, 3, M, M) xyz height scan."""

    clock_groups: tuple[str, ...] = ("gait",)
    """1D groups that, when the actor's observation set lists them, are appended to the proprio history as the input
    of phi_p (normalised with it): the gait clock of the CPU walking recipe. Not in the paper (see paper_map)."""

    embed_dim: int = 128
    """Paper: width of e_p, e_d, the pointwise terrain embeddings E^m, the attention query and e_pg (128)."""

    crop_size: int = 11
    """Paper: K, side of the gaze crop in scan cells (11)."""

    scan_size: int = SCAN_SIZE
    """Paper: M, side of the height scan in cells (21); checked against the observation's shape."""

    num_experts: int = 5
    """Paper: N_e, number of experts of the MoE action decoder (5)."""

    num_heads: int = 4
    """Heads of the cross-attention in the visuomotor fusion encoder (embed_dim must be divisible by it)."""

    activation: str = "relu"
    """Activation used throughout (any name rsl_rl.utils.resolve_nn_activation knows). ReLU: on the CPU, ELU's
    forward+backward over the conv feature maps cost ~16% of an update (torch profiler, docs/network.md)."""

    obs_normalization: bool = False
    """Normalise the proprio group with rsl-rl's EmpiricalNormalization (updated by ``update_normalization``)."""

    proprio_hidden_dims: tuple[int, ...] = (128,)
    """Hidden layers of the proprio encoder phi_p (480 -> hidden -> embed_dim)."""

    depth_channels: tuple[int, int] = (8, 8)
    """Channels of the depth encoder phi_d: conv 5x5 stride 2 -> conv 3x3 stride 2, then linear -> embed_dim."""

    roi_hidden_dim: int = 64
    """Hidden width of the gaze head f_roi ([e_d, e_p] -> hidden -> 2, sigmoid)."""

    roi_init_gain: float = 0.1
    """Scale of the initial weights of f_roi's last layer (its bias starts at 0), so the gaze starts near the
    centre (0.5, 0.5) of the scan while every f_roi parameter still receives gradient."""

    fixed_roi: tuple[float, float] = (0.5, 0.5)
    """Gaze r = (r_x, r_y) used by "inactive_gaze"; the default lands on the centre cell (10, 10) of the scan."""

    patch_channels: tuple[int, int] = (8, 8)
    """Channels of the two 3x3 (replicate-padded, size-preserving) convolutions over the cropped xyz patch."""

    coord_hidden_dim: int = 16
    """Width of the coordinate MLP (3 -> hidden -> hidden) over each cropped point's xyz."""

    point_z_reference: float = -0.78
    """Height the point features subtract from each cropped point's z [m, pelvis-relative yaw frame]: flat ground
    under the walking G1 (the scan's mean z there). Ours: the paper leaves the scan's scaling open."""

    point_z_scale: float = 0.1
    """Height the point features divide the offset z by [m]: a 10 cm riser is one unit, as one standard deviation
    of a (normalised) proprio channel. Raw, in metres, a 2 cm height difference moved the point features' input 50
    times less than a proprio channel's standard deviation, and the trained policy ignored the heights
    (docs/results.md, "TAGA over the terrains" 2k). Checkpoints without the normalisation load with 0 and 1
    (``PointFeatures``)."""

    point_xy_relative: bool = True
    """Give the point features each cropped point's x, y relative to the crop's centre sample (the gaze centre),
    not in the pelvis frame. Ours: with pelvis-frame x, y the crop's coordinates told the decoder where the gaze
    was, a copy of the proprio state through f_roi, and the trained action followed the gaze's position while
    ignoring the heights (docs/results.md, "TAGA over the terrains" 2k, 2l). Relative, e_pg can only carry what the
    terrain is around the gaze, and f_roi's gradient comes only from what it sees (and L_roi). The decoder still
    knows where the gaze is: r is a function of [e_d, e_p]. Checkpoints without it load absolute."""

    proj_hidden_dim: int = 128
    """Hidden width of the query head f_proj ([e_p, e_d] -> hidden -> embed_dim)."""

    gate_embed_dim: int = 64
    """Width of the gating network's hidden embedding e_g (the CMoE contrastive loss reads it)."""

    expert_hidden_dims: tuple[int, ...] = (64,)
    """Hidden layers of each expert MLP ([e_p, e_pg] -> hidden -> action)."""

    @classmethod
    def from_kwargs(cls, **kwargs) -> TagaConfig:
        """Build from constructor keyword arguments, rejecting unknown names (catches typos in train configs)."""
        known = {f.name for f in fields(cls)}
        unknown = set(kwargs) - known
        if unknown:
            raise TypeError(f"Unknown TagaActor config keys: {sorted(unknown)}; known: {sorted(known)}")
        cfg = cls(**kwargs)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Check value ranges and consistency."""
        if self.variant not in VARIANTS:
            raise ValueError(f"Unknown variant {self.variant!r}; expected one of {VARIANTS}")
        if self.embed_dim % self.num_heads != 0:
            raise ValueError("embed_dim must be divisible by num_heads")
        if self.crop_size < 1 or self.crop_size > self.scan_size:
            raise ValueError("crop_size must be in [1, scan_size]")
        if self.num_experts < 1:
            raise ValueError("num_experts must be >= 1")
        if not all(0.0 <= v <= 1.0 for v in self.fixed_roi) or len(self.fixed_roi) != 2:
            raise ValueError("fixed_roi must be two numbers in [0, 1]")

    @property
    def uses_depth(self) -> bool:
        """Whether the variant reads the depth image."""
        return self.variant != "hs_only"

    @property
    def gaze_mode(self) -> str:
        """"active" (learned f_roi), "fixed" (constant r) or "full" (no crop)."""
        return {"taga": "active", "hs_only": "active", "inactive_gaze": "fixed", "fullscan": "full"}[self.variant]


@dataclass
class TagaCriticConfig:
    """Configuration of :class:`taga.modules.critic.TagaCritic` (asymmetric critic).

    The critic reads every 1D group of its observation set (e.g. privileged, proprio), normalised together when
    ``obs_normalization`` is on, plus the full height scan through a small CNN and, when its set holds the depth
    group and ``use_depth`` allows, the depth image through a small CNN; an MLP maps the concatenation to the value.
    """

    scan_group: str = "height_scan"
    """Name of the (B, 3, M, M) height-scan group."""

    depth_group: str = "depth"
    """Name of the (B, 1, H, W) depth group."""

    use_depth: bool | None = None
    """True: require and read depth; False: ignore it even if present; None: read it iff the critic set holds it."""

    activation: str = "elu"
    """Activation used throughout."""

    obs_normalization: bool = False
    """Normalise the concatenated 1D groups with rsl-rl's EmpiricalNormalization."""

    hidden_dims: tuple[int, ...] = (256, 128)
    """Hidden layers of the value MLP."""

    scan_channels: tuple[int, int] = (16, 32)
    """Channels of the scan encoder: two 3x3 stride-2 convolutions (21 -> 10 -> 4), then linear."""

    scan_embed_dim: int = 128
    """Output width of the critic's scan encoder."""

    depth_channels: tuple[int, int] = (8, 8)
    """Channels of the critic's depth encoder (same layout as the actor's)."""

    depth_embed_dim: int = 64
    """Output width of the critic's depth encoder."""

    @classmethod
    def from_kwargs(cls, **kwargs) -> TagaCriticConfig:
        """Build from constructor keyword arguments, rejecting unknown names."""
        known = {f.name for f in fields(cls)}
        unknown = set(kwargs) - known
        if unknown:
            raise TypeError(f"Unknown TagaCritic config keys: {sorted(unknown)}; known: {sorted(known)}")
        return cls(**kwargs)
