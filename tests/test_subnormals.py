"""flush_subnormals (taga/common/subnormals.py): set first, it reaches torch's intra-op worker threads; set after
the pool exists, it reaches the calling thread only. Each case runs in a fresh interpreter (the flags are per
thread and inherited at thread creation, so this test process's own state must not leak in)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CASE = """
import torch
from taga.common.subnormals import flush_subnormals
torch.set_num_threads(2)
if {early}:
    flush_subnormals()
x = torch.full((1 << 22,), 1e-30)
y = x * 1e-10  # 1e-40: subnormal in float32 unless flushed; 4 M elements split over the worker threads
if not {early}:
    flush_subnormals()
    y = x * 1e-10
tiny = torch.finfo(torch.float32).tiny
print(int(((y != 0) & (y.abs() < tiny)).sum()))
"""


def _subnormals_left(early: bool) -> int:
    out = subprocess.run([sys.executable, "-c", CASE.format(early=early)], capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1])


def test_flush_before_the_pool_reaches_every_thread():
    assert _subnormals_left(early=True) == 0


def test_flush_after_the_pool_misses_the_worker_threads():
    import torch

    if torch.get_num_threads() < 2:
        pytest.skip("one core: no worker threads to miss")
    # the calling thread flushes its share, the workers (started before the call) keep theirs
    assert 0 < _subnormals_left(early=False) < (1 << 22)
