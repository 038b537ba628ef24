"""The terrain curriculum rule (paper Sec. 4, in Isaac Lab's wording), vectorised over envs.

At an env's reset, with the distance it walked from its spawn point during the episode:

* promote (level + 1) if it walked more than half a tile, ``distance > tile_length / 2``;
* otherwise demote (level - 1) if it walked less than half of what its commands asked for,
  ``distance < commanded_distance / 2``;
* otherwise stay. Levels are clamped at 0; an env promoted past the top level is sent to a level drawn
  uniformly from all levels, so solved envs keep revisiting the whole range.
"""

from __future__ import annotations

import numpy as np


def update_levels(levels, distance_walked, commanded_distance, tile_length: float, num_levels: int,
                  rng: np.random.Generator) -> np.ndarray:
    """New levels for the envs being reset (arrays of one shape; ``levels`` integer). Pure: the inputs
    are not modified. ``commanded_distance`` is e.g. |commanded planar velocity| x episode duration."""
    levels = np.asarray(levels)
    if not np.issubdtype(levels.dtype, np.integer):
        raise TypeError(f"levels must be integers, got dtype {levels.dtype}")
    if num_levels < 1:
        raise ValueError(f"num_levels must be at least 1, got {num_levels}")
    distance = np.asarray(distance_walked, dtype=np.float64)
    commanded = np.asarray(commanded_distance, dtype=np.float64)
    if distance.shape != levels.shape or commanded.shape != levels.shape:
        raise ValueError(f"levels {levels.shape}, distance_walked {distance.shape} and commanded_distance"
                         f" {commanded.shape} must have one shape")
    up = distance > tile_length / 2.0
    down = (distance < commanded / 2.0) & ~up
    new = np.maximum(levels + up.astype(levels.dtype) - down.astype(levels.dtype), 0)
    overflow = new >= num_levels
    new[overflow] = rng.integers(0, num_levels, size=int(overflow.sum()))
    return new
