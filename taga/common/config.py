"""A base for config dataclasses that travel through rsl-rl's plain-dict train config."""

from __future__ import annotations

import dataclasses


class DictConfig:
    """Mixin for dataclasses: ``to_dict()`` for the rsl-rl config, ``from_dict()`` back, naming unknown keys."""

    config_name: str = "config"
    """How error messages call this config (e.g. 'amp_cfg')."""

    def to_dict(self) -> dict:
        """Plain dict for the rsl-rl algorithm config."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, cfg):
        """Build from a dict (as stored in the rsl-rl config), or pass an instance through."""
        if isinstance(cfg, cls):
            return cfg
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ValueError(f"{cls.config_name} has unknown keys {unknown}; known keys: {sorted(known)}")
        return cls(**cfg)
