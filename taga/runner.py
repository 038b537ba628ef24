"""rsl-rl's OnPolicyRunner with safe checkpoints.

* Checkpoints are written atomically (temporary file in the same folder, then ``os.replace``), so an
  interrupted save never leaves a half-written ``model_*.pt``.
* Each checkpoint records its task and actor variant; loading one from another variant raises a
  clear error instead of a wall of state-dict key mismatches.
* Loading uses ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import os
import tempfile

import torch
from rsl_rl.runners import OnPolicyRunner


class CheckpointMismatchError(RuntimeError):
    """A checkpoint was written by another task or actor variant."""


def atomic_torch_save(obj, path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".pt", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


class TagaRunner(OnPolicyRunner):
    """OnPolicyRunner + checkpoint metadata, atomic saves and safe loads."""

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu", meta: dict | None = None):
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self.meta = dict(meta or {})

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = {**(infos or {}), "meta": self.meta}
        atomic_torch_save(saved, path)
        self.logger.save_model(path, self.current_learning_iteration)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None) -> dict:
        if not os.path.isfile(path):
            raise FileNotFoundError(f"checkpoint not found: {path}")
        loaded = torch.load(path, weights_only=True, map_location=map_location)
        theirs = (loaded.get("infos") or {}).get("meta", {})
        for key in ("task", "variant"):
            if key in theirs and key in self.meta and theirs[key] != self.meta[key]:
                raise CheckpointMismatchError(
                    f"checkpoint {path} was trained with {key}='{theirs[key]}', this run uses {key}='{self.meta[key]}'"
                )
        try:
            load_iteration = self.alg.load(loaded, load_cfg, strict)
        except RuntimeError as e:
            raise CheckpointMismatchError(f"checkpoint {path} does not fit this model: {e}") from e
        if load_iteration:
            self.current_learning_iteration = loaded["iter"]
        return loaded.get("infos")
