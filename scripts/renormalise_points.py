"""Move a TAGA checkpoint's point features to another height normalisation without changing what the policy does.

    python scripts/renormalise_points.py logs/g1_taga/<run>/model_2480.pt logs/g1_taga/<new run>/model_2480.pt
        [--z_reference -0.78] [--z_scale 0.1] [--xy keep|relative|absolute]

The actor's point features read each cropped point as (x, y, (z - z_reference) / z_scale)
(``TagaConfig.point_z_reference``, ``point_z_scale``); checkpoints trained before that normalisation read raw z
(they load with 0 and 1). This script sets the new normalisation in the checkpoint's actor and re-parameterises
the first convolution and the first coordinate layer of the point features so that the actor's output is
unchanged (``PointFeatures.renormalise``); every other part of the checkpoint (critic, optimiser, AMP, CMoE,
env state, iteration, metadata) is copied as it is, and so is its resume sidecar, so
``python train.py --task g1_taga --resume --checkpoint <out>`` continues the run in the new folder with the new
input scaling. Adam's moments of the four re-parameterised tensors are kept: its step is invariant to a
per-parameter rescaling of the gradient, and the offset's share is re-learnt within a few updates.
Why: docs/results.md, "TAGA over the terrains" 2k. Written atomically.

``--xy relative`` also switches the point features to x, y relative to the crop's centre
(``TagaConfig.point_xy_relative``). That one is *not* function-preserving: the gaze's position leaves the
features, and the policy has to re-learn what it read from it (docs/results.md 2l). The default, ``keep``, leaves
the checkpoint's choice as it is.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from taga.modules import TagaConfig  # noqa: E402
from taga.modules.layers import PointFeatures  # noqa: E402
from taga.runner import load_checkpoint_to_derive, save_derived_checkpoint  # noqa: E402

PREFIX = "net.point_features."


def renormalise_state_dict(actor_sd: dict, z_reference: float, z_scale: float, xy: str = "keep") -> dict:
    """A copy of ``actor_sd`` (a TagaActor state dict) with its point features moved to the new normalisation;
    ``xy`` ("keep", "relative", "absolute") sets whether x, y are read relative to the crop's centre."""
    if xy not in ("keep", "relative", "absolute"):
        raise ValueError(f"xy must be keep, relative or absolute, got {xy!r}")
    sub = {k[len(PREFIX):]: v for k, v in actor_sd.items() if k.startswith(PREFIX)}
    if "cnn.0.weight" not in sub or "coord_mlp.0.weight" not in sub:
        raise SystemExit("the checkpoint's actor has no point features (TAGA-FullScan or another model)")
    c1, c2 = int(sub["cnn.0.weight"].shape[0]), int(sub["cnn.2.weight"].shape[0])
    pf = PointFeatures((c1, c2), int(sub["coord_mlp.0.weight"].shape[0]), "elu")  # activation holds no weights
    pf.load_state_dict(sub)  # raw checkpoints get the identity normalisation here
    pf.renormalise(z_reference, z_scale)
    if xy != "keep":
        pf.set_xy_relative(xy == "relative")
    out = {k: v for k, v in actor_sd.items() if not k.startswith(PREFIX)}
    out.update({PREFIX + k: v.detach().clone() for k, v in pf.state_dict().items()})
    return out


def main(argv=None) -> None:
    cfg = TagaConfig()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("out")
    p.add_argument("--z_reference", type=float, default=cfg.point_z_reference)
    p.add_argument("--z_scale", type=float, default=cfg.point_z_scale)
    p.add_argument("--xy", choices=("keep", "relative", "absolute"), default="keep",
                   help="x, y relative to the crop's centre or absolute (changes the policy); keep: as it is")
    a = p.parse_args(argv)
    try:
        ckpt = load_checkpoint_to_derive(a.checkpoint, a.out)
    except ValueError as err:
        raise SystemExit(str(err)) from err
    ckpt["actor_state_dict"] = renormalise_state_dict(ckpt["actor_state_dict"], a.z_reference, a.z_scale, a.xy)
    copied = save_derived_checkpoint(ckpt, a.checkpoint, a.out)
    xy = "" if a.xy == "keep" else f", x, y {a.xy}"
    print(f"wrote {a.out} (point z - {a.z_reference} over {a.z_scale}{xy})" + (" and its sidecar" if copied else ""))


if __name__ == "__main__":
    main()
