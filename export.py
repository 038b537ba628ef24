"""Export a trained actor for onboard inference: ONNX and TorchScript, named inputs, checked against PyTorch.

    python export.py --checkpoint logs/g1_taga/<run>/model_1500.pt --out exported/
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from evaluate import load_policy


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", default="exported")
    args = p.parse_args(argv)
    _, policy = load_policy(args.checkpoint)
    if not hasattr(policy, "as_onnx") or not hasattr(policy, "inspect"):
        raise SystemExit("export.py exports TAGA actors (task g1_taga); rsl-rl's runner exports MLP actors")
    from taga.modules.export import export_actor

    paths = export_actor(policy, args.out)
    import onnxruntime as ort

    wrapper = policy.as_onnx(verbose=False).eval()
    inputs = wrapper.get_dummy_inputs()
    names = wrapper.input_names
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(paths["onnx"], opts, providers=["CPUExecutionProvider"])
    feed = {n: torch.randn_like(x).numpy() if n != "depth" else torch.rand_like(x).numpy() for n, x in zip(names, inputs)}
    onnx_out = sess.run(None, feed)[0]
    with torch.no_grad():
        torch_out = wrapper(*[torch.from_numpy(feed[n]) for n in names]).numpy()
        jit_out = torch.jit.load(paths["jit"])(*[torch.from_numpy(feed[n]) for n in names]).numpy()
    times = []
    for _ in range(200):
        t = time.perf_counter()
        sess.run(None, feed)
        times.append(time.perf_counter() - t)
    print(f"wrote {paths['onnx']} and {paths['jit']} (inputs: {', '.join(names)})")
    print(f"max |onnx - torch| = {np.abs(onnx_out - torch_out).max():.2e}, max |jit - torch| = {np.abs(jit_out - torch_out).max():.2e}")
    print(f"ONNX Runtime batch-1 latency, 1 thread: median {1e3 * np.median(times):.3f} ms")


if __name__ == "__main__":
    main()
