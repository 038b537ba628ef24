"""Export of a TagaActor to ONNX and TorchScript.

``export_actor(actor, out_dir)`` writes ``policy.onnx`` and ``policy.pt`` the way rsl-rl's
``OnPolicyRunner.export_policy_to_onnx`` / ``export_policy_to_jit`` do (``as_onnx`` / ``as_jit`` deep copies, ONNX
opset 18 via ``torch.onnx.export``'s default exporter), except that the ONNX batch dimension is left dynamic.
Inputs are named ``proprio``, ``depth``, ``height_scan`` ("hs_only": no ``depth``); the output is ``actions``.
"""

from __future__ import annotations

import os

import torch

ONNX_OPSET = 18


def export_actor(actor, out_dir: str, onnx_name: str = "policy.onnx", jit_name: str = "policy.pt",
                 dynamic_batch: bool = True) -> dict[str, str]:
    """Write the actor's deterministic policy as ONNX and TorchScript files; returns {"onnx": path, "jit": path}."""
    os.makedirs(out_dir, exist_ok=True)
    onnx_path = os.path.join(out_dir, onnx_name)
    jit_path = os.path.join(out_dir, jit_name)

    jit_model = actor.as_jit().to("cpu").eval()
    torch.jit.script(jit_model).save(jit_path)

    onnx_model = actor.as_onnx(verbose=False).to("cpu").eval()
    kwargs = {}
    dummy = onnx_model.get_dummy_inputs()
    if dynamic_batch:
        # torch.export specialises size-1 dimensions, so trace with batch 2 and declare the batch dimension dynamic
        dummy = tuple(x.expand(2, *x.shape[1:]).contiguous() for x in dummy)
        batch = torch.export.Dim("batch", min=1, max=65536)
        kwargs["dynamic_shapes"] = tuple({0: batch} for _ in onnx_model.input_names)
    torch.onnx.export(
        onnx_model,
        dummy,
        onnx_path,
        export_params=True,
        opset_version=ONNX_OPSET,
        input_names=onnx_model.input_names,
        output_names=onnx_model.output_names,
        **kwargs,
    )
    return {"onnx": onnx_path, "jit": jit_path}
