"""Set a checkpoint's action noise: the Gaussian policy's standard deviation, every action dimension to ``--std``.

    python scripts/set_action_std.py logs/g1_taga/<run>/model_3040.pt logs/g1_taga/<new run>/model_3040.pt --std 0.5

The std is a learnt parameter, but it moves with the same Adam step size as every weight, and the adaptive
learning rate holds that step near 1e-5 late in a g1_taga run (the KL budget is spent by the decoder): from there
the std moves about 2e-4 per iteration, so an std that the entropy bonus pushed up over thousands of iterations
would take as many to come down after the bonus is lowered (docs/results.md, "TAGA over the terrains" 2l). This
script sets it directly and changes nothing else: the mean action is the checkpoint's, and so are the optimiser's
moments, the critic, AMP, CMoE and the env state. Its resume sidecar is copied, so ``train.py --resume
--checkpoint <out>`` continues the run (with the new exploration noise) in the new folder. Written atomically.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from taga.runner import load_checkpoint_to_derive, save_derived_checkpoint  # noqa: E402


def set_std(actor_sd: dict, std: float) -> tuple[dict, float]:
    """A copy of ``actor_sd`` with the action std set to ``std`` in every dimension, and the old mean std."""
    if not std > 0.0:
        raise ValueError(f"the std must be positive, got {std}")
    out = dict(actor_sd)
    if "distribution.std_param" in out:  # rsl-rl's std_type "scalar"
        old = out["distribution.std_param"]
        out["distribution.std_param"] = torch.full_like(old, std)
        return out, float(old.mean())
    if "distribution.log_std_param" in out:  # std_type "log"
        old = out["distribution.log_std_param"]
        out["distribution.log_std_param"] = torch.full_like(old, math.log(std))
        return out, float(old.exp().mean())
    raise SystemExit("the checkpoint's actor has no learnt Gaussian std (distribution.std_param / log_std_param)")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("out")
    p.add_argument("--std", type=float, required=True, help="the new action std, every dimension")
    a = p.parse_args(argv)
    try:
        ckpt = load_checkpoint_to_derive(a.checkpoint, a.out)
    except ValueError as err:
        raise SystemExit(str(err)) from err
    ckpt["actor_state_dict"], old = set_std(ckpt["actor_state_dict"], a.std)
    copied = save_derived_checkpoint(ckpt, a.checkpoint, a.out)
    print(f"wrote {a.out} (action std {old:.3f} -> {a.std:.3f})" + (" and its sidecar" if copied else ""))


if __name__ == "__main__":
    main()
