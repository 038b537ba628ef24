"""Flush-to-zero for subnormal floats, set before any thread pool starts.

Weight decay (the AMP discriminator's, ``AmpCfg.weight_decay`` / ``logit_weight_decay``) shrinks weights that get
no gradient geometrically toward 0; in float32 they end as subnormal numbers and stay there (a subnormal times
``1 - eps`` rounds back to itself), and the gradients through them are subnormal too. x86 CPUs compute with
subnormals in a slow microcode path: over a g1_taga run the PPO update doubled in time (5.3 s -> 10.3 s per
iteration by iteration 772, 2,639 subnormal weights in the discriminator; docs/results.md). With flush-to-zero
and denormals-are-zero the same update took 5.2 s again.

The flags live in each thread's MXCSR register and a new thread inherits its creator's (POSIX: the floating-point
environment is inherited by pthread_create), so they must be set on the main thread before torch's intra-op
pool, MuJoCo's batch threads and numba's workers exist: ``torch.set_flush_denormal(True)`` later reaches only the
calling thread (measured: no change when called after the first update).
"""

from __future__ import annotations

import torch


def flush_subnormals() -> bool:
    """Turn on flush-to-zero / denormals-are-zero for this thread and every thread it starts later. Returns
    whether the CPU supports it (torch.set_flush_denormal). Call first thing in an entry point's main, on the
    main thread before the first parallel op; later it reaches the calling thread only."""
    return bool(torch.set_flush_denormal(True))


__all__ = ["flush_subnormals"]
