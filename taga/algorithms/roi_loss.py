"""Gaze boundary loss L_roi (paper Appendix D, "Gaze Boundary Loss").

    L_roi = 1/(2B) * sum_i ( [m - r_i^x]_+ + [r_i^x - (1 - m)]_+ + [m - r_i^y]_+ + [r_i^y - (1 - m)]_+ )

with r_i in [0, 1]^2 the normalised gaze location of sample i, m the boundary margin and [.]_+ = max(., 0).
The loss is zero for every gaze that keeps a margin m from all four edges of the normalised scan domain.
"""

from __future__ import annotations

import torch

ROI_MARGIN = 0.05
"""Boundary margin m of the paper (Appendix D)."""


def roi_boundary_loss(roi: torch.Tensor, margin: float = ROI_MARGIN) -> torch.Tensor:
    """L_roi of a batch of gaze locations.

    Args:
        roi: (B, 2) normalised gaze locations (r^x, r^y). B is the number of rows given: with symmetry
            augmentation TagaPPO passes the whole augmented batch (originals and mirrors), so B counts both.
        margin: the boundary margin m.

    Returns:
        A scalar: the sum of the four hinge terms over the batch, divided by 2B (the paper's normalisation).
    """
    if roi.dim() != 2 or roi.shape[-1] != 2:
        raise ValueError(f"roi must have shape (B, 2), got {tuple(roi.shape)}")
    if roi.shape[0] == 0:
        raise ValueError("roi_boundary_loss of an empty batch")
    low = torch.relu(margin - roi)
    high = torch.relu(roi - (1.0 - margin))
    return (low + high).sum() / (2 * roi.shape[0])
