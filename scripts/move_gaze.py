"""Move a TAGA checkpoint's gaze: shift f_roi's last bias so the gaze's mean r_x over a batch becomes ``--r_x``.

    python scripts/move_gaze.py logs/g1_taga/<run>/model_2660.pt logs/g1_taga/<new run>/model_2660.pt --r_x 0.52

The gaze r = sigmoid(f_roi([e_d, e_p])) drifted behind the pelvis during training, over ground whose heights hardly
vary, and the policy stopped reading the scan (docs/results.md, "TAGA over the terrains" 2k). This script puts the
gaze's x back ahead of the robot without touching anything else: the mean r_x is measured on the checkpoint's
task (clean conditions, ``--num_envs`` envs, the second half of ``--steps`` steps of the deterministic policy),
and the x entry of f_roi's last bias is shifted by logit(r_x) - logit(mean r_x), which moves every sample's gaze
logit by the same amount (so the mean r_x lands near, not exactly on, ``--r_x``). The policy's action changes
with it (``scripts/kl_share.py``'s third table says by how much). Every other part of the checkpoint and its
resume sidecar are copied, so ``train.py --resume --checkpoint <out>`` continues the run in the new folder.
Written atomically.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import load_checkpoint_to_derive, save_derived_checkpoint  # noqa: E402


def mean_gaze(checkpoint: str, num_envs: int = 32, steps: int = 100, seed: int = 0) -> torch.Tensor:
    """(2,) mean gaze r of the deterministic policy on the checkpoint's task over the second half of ``steps``
    steps (the gaze of the first steps after a spawn, still standing, lies further ahead than the walking one)."""
    factory, policy = load_policy(checkpoint)
    env = G1TagaEnv(factory().env, num_envs=num_envs, seed=seed)
    try:
        obs = env.get_observations()
        rois = []
        with torch.inference_mode():
            for _ in range(steps):
                obs, _, _, _ = env.step(policy(obs))
                rois.append(policy.last_aux["roi"].clone())  # the inference policy is the actor itself
    finally:
        env.close()
    return torch.cat(rois[steps // 2:]).mean(0)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("out")
    p.add_argument("--r_x", type=float, required=True, help="the mean gaze r_x to move to, in (0, 1) (0.5: 0.3 m ahead)")
    p.add_argument("--num_envs", type=int, default=32)
    p.add_argument("--steps", type=int, default=100)
    a = p.parse_args(argv)
    if not 0.0 < a.r_x < 1.0:
        raise SystemExit(f"--r_x must lie in (0, 1), got {a.r_x}")
    try:
        ckpt = load_checkpoint_to_derive(a.checkpoint, a.out)
    except ValueError as err:
        raise SystemExit(str(err)) from err
    sd = ckpt["actor_state_dict"]
    keys = sorted(k for k in sd if k.startswith("net.f_roi.") and k.endswith(".bias"))
    if not keys:
        raise SystemExit(f"{a.checkpoint} has no learned gaze (f_roi): TAGA-FullScan or -InactiveGaze?")
    last = max(keys, key=lambda k: int(k.split(".")[2]))  # f_roi's last Linear
    r = float(mean_gaze(a.checkpoint, a.num_envs, a.steps)[0])
    shift = float(torch.logit(torch.tensor(a.r_x)) - torch.logit(torch.tensor(r)))
    sd[last] = sd[last].clone()
    sd[last][0] += shift
    copied = save_derived_checkpoint(ckpt, a.checkpoint, a.out)
    print(f"wrote {a.out}" + (" and its sidecar" if copied else "")
          + f": mean gaze r_x {r:.3f} -> {a.r_x} ({last} x entry {shift:+.3f})")


if __name__ == "__main__":
    main()
