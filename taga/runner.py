"""rsl-rl's OnPolicyRunner with safe checkpoints that resume a run exactly.

* Checkpoints are written atomically (temporary file in the same folder, then ``os.replace``), so an
  interrupted save never leaves a half-written ``model_*.pt``.
* Each checkpoint records its task and actor variant; loading one from another variant raises a
  clear error instead of a wall of state-dict key mismatches.
* Loading uses ``torch.load(..., weights_only=True)``.
* A checkpoint carries the whole training state (``load`` with ``load_cfg=None`` restores it): the algorithm's
  (models with their observation normalisers, optimisers, adaptive learning rate, CMoE prototypes,
  discriminator with its normaliser), the count of finished iterations, the env's (``G1TagaEnv.state_dict``:
  curriculum, running episodes, its generators), the global RNGs (torch, CUDA, numpy, python) and the logger's
  episode statistics.
* The two large parts go into a sidecar file ``resume_<checkpoint name>`` beside the checkpoint: the AMP replay
  buffer (108.8 MB when full at the default 200 000 pairs) and the env's running episodes (MuJoCo states, held
  depth frames and scans, ...: ~25 kB per env). A runner keeps the sidecars of its newest ``keep_resume_files``
  checkpoints and deletes its older ones, so a long run does not store 100+ MB per checkpoint. Resuming from a
  checkpoint with its sidecar continues the run bit for bit (tests/test_resume.py); without it (an older
  checkpoint, a copied file) the curriculum levels, generators, models and optimisers are restored, every env
  starts a new episode on its saved tile and the replay buffer refills from the next rollouts (a printed note
  says so).
* Iterations are counted across resumes: ``iter`` (rsl-rl's key) is the last finished iteration and
  ``iterations_done`` the count; a resumed ``learn`` starts at iteration ``iterations_done`` (rsl-rl's own load
  would run iteration ``iter`` a second time), so logs and ``model_<it>.pt`` names continue the first session's.
* ``request_stop`` (train.py calls it on the first Ctrl-C / SIGTERM) ends ``learn`` with TrainingStopped once the
  current iteration is finished: a checkpoint saved then resumes exactly.
* Multi-process runs (torchrun, taga.distributed): the runner joins the process group itself when none is
  initialised (NCCL on ``cuda:LOCAL_RANK``, gloo on the CPU: rsl-rl's setup is CUDA-only). A stop request on any
  rank stops every rank after the same iteration. Rank 0 logs and writes the checkpoints (models, optimisers,
  iteration count, its own env, generators, logger and replay buffer); every other rank r writes the state that
  is its own (env with its running episodes, global generators, logger, AMP replay buffer) at the same points
  into ``resume_rank<r>_<checkpoint name>`` beside the checkpoint, with the checkpoint's token. On a resume
  every rank loads the checkpoint's models and optimisers and its own part; a rank whose part is missing (a run
  resumed on more ranks, a file not copied) keeps its fresh env (new episodes, its own seed's curriculum start
  and generators) and refills its replay buffer, with a printed note.
"""

from __future__ import annotations

import os
import random
import shutil
import tempfile

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from taga import distributed


class CheckpointMismatchError(RuntimeError):
    """A checkpoint was written by another task or actor variant."""


class TrainingStopped(Exception):
    """Raised out of ``learn`` after the iteration in which ``TagaRunner.request_stop`` was called."""


RESUME_PREFIX = "resume_"
"""File-name prefix of a checkpoint's sidecar: ``resume_model_100.pt`` beside ``model_100.pt``."""

RESUME_KEYS = ("env", "rng", "logger")
"""load_cfg keys of the runner's parts; a missing key follows load_cfg["iteration"] (a resume restores them,
a fine-tuning start from another run's weights does not)."""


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


def resume_sidecar(path: str) -> str:
    """The sidecar file (replay buffer, running episodes) of checkpoint ``path``."""
    folder, name = os.path.split(path)
    return os.path.join(folder, RESUME_PREFIX + name)


def load_checkpoint_to_derive(source: str, out: str) -> dict:
    """The train.py checkpoint at ``source``, loaded (weights only, on the CPU) to be edited and written to
    ``out`` with :func:`save_derived_checkpoint`. Raises ValueError if ``out`` is ``source`` or ``source`` holds
    no actor."""
    if os.path.abspath(source) == os.path.abspath(out):
        raise ValueError("write the edited checkpoint to another file than its source")
    ckpt = torch.load(source, weights_only=True, map_location="cpu")
    if "actor_state_dict" not in ckpt:
        raise ValueError(f"{source} is no train.py checkpoint (no actor_state_dict)")
    return ckpt


def save_derived_checkpoint(ckpt: dict, source: str, out: str) -> bool:
    """Write ``ckpt``, a checkpoint edited from the one at ``source``, to ``out`` (atomically), with a copy of
    the source's resume sidecar if it has one (renamed for ``out``, same token): a resume from ``out`` then
    continues the source run's episodes and replay buffer. Returns whether a sidecar was copied."""
    if os.path.abspath(source) == os.path.abspath(out):
        raise ValueError("write the edited checkpoint to another file than its source")
    side = resume_sidecar(source)
    copied = os.path.isfile(side)
    if copied:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        shutil.copyfile(side, resume_sidecar(out))
        if "resume_file" in ckpt:  # the checkpoint names its sidecar
            ckpt = {**ckpt, "resume_file": {**ckpt["resume_file"], "name": os.path.basename(resume_sidecar(out))}}
    atomic_torch_save(ckpt, out)
    return copied


def rank_sidecar(path: str, rank: int) -> str:
    """The file of rank ``rank``'s own resume state (env, generators, logger, replay buffer) of checkpoint ``path``
    in a multi-process run: ``resume_rank1_model_100.pt`` beside ``model_100.pt``."""
    folder, name = os.path.split(path)
    return os.path.join(folder, f"{RESUME_PREFIX}rank{rank}_{name}")


def global_rng_state() -> dict:
    """torch's, CUDA's (if initialised), numpy's legacy and python's global generator states, weights_only-safe."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "gauss": float(gauss)},
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_global_rng_state(state: dict) -> list[str]:
    """Restore ``global_rng_state``; returns notes on what could not be restored."""
    torch.set_rng_state(state["torch"].cpu())
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].cpu().numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    random.setstate(state["python"])
    notes = []
    if "cuda" in state and torch.cuda.is_available():
        if len(state["cuda"]) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all([t.cpu() for t in state["cuda"]])
        else:
            notes.append(f"CUDA generators ({len(state['cuda'])} saved, {torch.cuda.device_count()} devices here)")
    return notes


class TagaLogger(Logger):
    """rsl-rl's Logger that counts finished iterations, can stop ``learn`` between iterations and saves its
    episode statistics (the last 100 episodes' returns and lengths, the running sums, the totals)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.is_distributed = bool(kwargs.get("is_distributed", False))
        """Part of a multi-process run: a stop request on one rank stops all of them after the same iteration."""
        self.iterations_done = 0
        """Learning iterations finished (the next iteration's index)."""
        self.stop_requested = False
        """Set by TagaRunner.request_stop: the next finished iteration raises TrainingStopped."""
        self.after_log = None
        """Called with the iteration after it is logged (unless stopping): ranks > 0 save their resume part there."""

    def log(self, it: int, *args, **kwargs) -> None:
        super().log(it, *args, **kwargs)
        self.iterations_done = it + 1
        stop = self.stop_requested
        if self.is_distributed:  # every rank logs every iteration: one flag all-reduced, all ranks stop alike
            flag = torch.tensor([int(stop)], device=self.device)
            torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
            stop = bool(flag.item())
        if stop:
            self.stop_requested = False
            raise TrainingStopped(it)
        if self.after_log is not None:
            self.after_log(it)

    def state_dict(self) -> dict:
        return {
            "rewbuffer": [float(v) for v in self.rewbuffer],
            "lenbuffer": [float(v) for v in self.lenbuffer],
            "cur_reward_sum": self.cur_reward_sum.detach().cpu().clone(),
            "cur_episode_length": self.cur_episode_length.detach().cpu().clone(),
            "tot_timesteps": int(self.tot_timesteps),
            "tot_time": float(self.tot_time),
        }

    def load_state_dict(self, state: dict) -> None:
        if tuple(state["cur_reward_sum"].shape) != tuple(self.cur_reward_sum.shape):
            raise ValueError(f"logger state of {state['cur_reward_sum'].shape[0]} envs, this run has {self.num_envs}")
        self.rewbuffer.clear()
        self.rewbuffer.extend(state["rewbuffer"])
        self.lenbuffer.clear()
        self.lenbuffer.extend(state["lenbuffer"])
        self.cur_reward_sum = state["cur_reward_sum"].to(self.device, copy=True)
        self.cur_episode_length = state["cur_episode_length"].to(self.device, copy=True)
        self.tot_timesteps = state["tot_timesteps"]
        self.tot_time = state["tot_time"]


class TagaRunner(OnPolicyRunner):
    """OnPolicyRunner + checkpoint metadata, atomic saves, safe loads and exact resumes."""

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu", meta: dict | None = None,
                 keep_resume_files: int = 1):
        """``keep_resume_files``: how many of this runner's newest checkpoints keep their sidecar (0: all)."""
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self.meta = dict(meta or {})
        if keep_resume_files < 0:
            raise ValueError(f"keep_resume_files must be >= 0, got {keep_resume_files}")
        self.keep_resume_files = keep_resume_files
        self.logger = TagaLogger(
            log_dir=log_dir, cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device,
        )
        self.episodes_restored = False
        """True after a load that restored the env's running episodes: the next ``learn`` keeps their clocks."""
        self._sidecars: list[str] = []
        """Sidecars this runner wrote, oldest first."""
        self.run_id = os.urandom(8).hex()
        """Names this runner's saves (rank 0's, shared by every rank): a rank's resume file matches its checkpoint."""
        if self.is_distributed:
            self.run_id = distributed.broadcast_object(self.run_id)
            if self.gpu_global_rank != 0:
                self.logger.after_log = self._save_rank_part_periodically

    @property
    def is_rank_zero(self) -> bool:
        """This process logs and writes checkpoints (always, outside a multi-process run)."""
        return not self.is_distributed or self.gpu_global_rank == 0

    def _configure_multi_gpu(self) -> None:
        """rsl-rl's multi-GPU setup, also on the CPU: a multi-process run (``WORLD_SIZE`` > 1 or an initialised
        process group) joins the group with NCCL on ``cuda:LOCAL_RANK`` or gloo on the CPU (taga.distributed)."""
        initialised = torch.distributed.is_available() and torch.distributed.is_initialized()
        info = distributed.dist_info()
        world = torch.distributed.get_world_size() if initialised else info.world_size
        self.gpu_world_size = world
        self.is_distributed = world > 1
        if not self.is_distributed:
            self.gpu_local_rank = 0
            self.gpu_global_rank = 0
            self.cfg["multi_gpu"] = None
            return
        if not initialised and not distributed.launched_distributed():
            raise RuntimeError("a multi-process run needs torchrun's environment (WORLD_SIZE, RANK, LOCAL_RANK, ...)")
        if initialised:
            info = distributed.DistInfo(rank=torch.distributed.get_rank(), local_rank=info.local_rank,
                                        world_size=world, local_world_size=info.local_world_size)
        self.gpu_local_rank = info.local_rank
        self.gpu_global_rank = info.rank
        self.cfg["multi_gpu"] = {"global_rank": info.rank, "local_rank": info.local_rank, "world_size": world}
        dev = torch.device(self.device)
        if dev.type == "cuda" and dev.index != info.local_rank:
            raise ValueError(f"device '{self.device}' does not match local rank {info.local_rank}: use cuda:{info.local_rank}")
        distributed.init_process_group(dev, info)

    @property
    def iterations_done(self) -> int:
        """Learning iterations finished in this run, across resumes."""
        return self.logger.iterations_done

    def request_stop(self) -> None:
        """Make ``learn`` raise TrainingStopped once the current iteration is finished (e.g. from a signal
        handler): the runner is then between iterations, and a checkpoint saved there resumes exactly."""
        self.logger.stop_requested = True

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        """rsl-rl's learn; after a load that restored running episodes, their clocks are not re-randomised."""
        if self.episodes_restored and init_at_random_ep_len:
            print("resume: the restored episodes keep their clocks (no init_at_random_ep_len)")
            init_at_random_ep_len = False
        self.episodes_restored = False
        super().learn(num_learning_iterations, init_at_random_ep_len=init_at_random_ep_len)
        if not self.is_rank_zero and self.logger.log_dir is not None:  # rank 0's final checkpoint, this rank's part
            self.save(os.path.join(self.logger.log_dir, f"model_{self.current_learning_iteration}.pt"))

    def _save_rank_part_periodically(self, it: int) -> None:
        """After iteration ``it`` on a rank > 0: its resume part of the checkpoint rank 0 saves there (rsl-rl's
        ``learn`` saves every ``save_interval`` iterations where the logger writes, i.e. on rank 0 only)."""
        if self.logger.log_dir is not None and it % self.cfg["save_interval"] == 0:
            self.save(os.path.join(self.logger.log_dir, f"model_{it}.pt"))

    def _rank_token(self) -> str:
        return f"{self.run_id}-{self.iterations_done}"

    # ------------------------------------------------------------------------------------------ checkpoints
    def save(self, path: str, infos: dict | None = None, exact: bool = True) -> None:
        """Write a checkpoint of the whole training state and its sidecar (see the module docstring).

        ``exact=False`` is for a save that may interrupt a step or an update (KeyboardInterrupt): no sidecar is
        written (the running episodes and the replay buffer may be half updated), so a resume from it starts new
        episodes on the saved curriculum levels with the replay buffer refilled; marked ``infos["inexact"]``.

        In a multi-process run rank 0 writes the checkpoint and every other rank its own part (``rank_sidecar``);
        every rank calls ``save`` with the same path (``learn`` does, and train.py on a stop).
        """
        if not self.is_rank_zero:
            self._save_rank_part(path, exact)
            return
        saved = self.alg.save()
        side = {}
        replay = saved.pop("amp_replay_state", None)
        if replay is not None:
            side["amp_replay_state"] = replay
        done = self.iterations_done
        saved["iter"] = max(done - 1, 0)  # rsl-rl's key: the last finished iteration
        saved["iterations_done"] = done
        saved["infos"] = {**(infos or {}), "meta": self.meta}
        if not exact:
            saved["infos"]["inexact"] = True
        if hasattr(self.env, "state_dict"):
            env_state = self.env.state_dict(episodes=exact)
            if "episodes" in env_state:
                side["env_episodes"] = env_state.pop("episodes")
            saved["env_state"] = env_state
        saved["rng_state"] = global_rng_state()
        saved["logger_state"] = self.logger.state_dict()
        if self.is_distributed:
            saved["ranks"] = {"world_size": self.gpu_world_size, "token": self._rank_token()}
        sidecar = resume_sidecar(path) if exact and side else None
        if sidecar is not None:
            token = f"{done}-{os.urandom(8).hex()}"
            atomic_torch_save({**side, "token": token}, sidecar)
            saved["resume_file"] = {"name": os.path.basename(sidecar), "token": token}
        atomic_torch_save(saved, path)
        if sidecar is not None:
            self._sidecars = [p for p in self._sidecars if p != sidecar] + [sidecar]
            while self.keep_resume_files and len(self._sidecars) > self.keep_resume_files:
                old = self._sidecars.pop(0)
                if os.path.exists(old):
                    os.remove(old)
        self.logger.save_model(path, max(done - 1, 0))

    def _save_rank_part(self, path: str, exact: bool) -> None:
        """A rank > 0's own resume state of checkpoint ``path``: env (with its running episodes when ``exact``),
        global generators, logger statistics and (when ``exact``) the AMP replay buffer."""
        part = {"token": self._rank_token(), "rank": self.gpu_global_rank, "rng_state": global_rng_state(),
                "logger_state": self.logger.state_dict()}
        if hasattr(self.env, "state_dict"):
            part["env_state"] = self.env.state_dict(episodes=exact)
        if exact and getattr(self.alg, "discriminator", None) is not None:
            part["amp_replay_state"] = self.alg.replay_state()
        if not exact:
            part["inexact"] = True
        target = rank_sidecar(path, self.gpu_global_rank)
        atomic_torch_save(part, target)
        if not exact:
            return
        self._sidecars = [p for p in self._sidecars if p != target] + [target]
        while self.keep_resume_files and len(self._sidecars) > self.keep_resume_files:
            old = self._sidecars.pop(0)
            if os.path.exists(old):
                os.remove(old)

    def _read_rank_part(self, path: str, loaded: dict, map_location: str | None) -> tuple[list[str], bool]:
        """On a rank > 0: replace rank 0's own state in ``loaded`` (env, generators, logger, replay buffer) by this
        rank's from its resume file, or drop it (this rank then keeps its fresh env) when the file is missing.
        Returns the notes and whether the rank's part was there."""
        for key in ("env_state", "rng_state", "logger_state", "amp_replay_state", "resume_file"):
            loaded.pop(key, None)
        ranks = loaded.get("ranks")
        target = rank_sidecar(path, self.gpu_global_rank)
        name = os.path.basename(target)
        if ranks is None:
            why = "the checkpoint is from a single-process run"
        elif not os.path.isfile(target):
            why = f"{name} is not beside the checkpoint"
        else:
            part = torch.load(target, weights_only=True, map_location=map_location)
            if part.get("token") != ranks["token"]:
                why = f"{name} belongs to another save"
            else:
                for key in ("env_state", "rng_state", "logger_state", "amp_replay_state"):
                    if key in part:
                        loaded[key] = part[key]
                inexact = ["an exact resume of this rank: its part was saved inside an iteration"]
                return (inexact if part.get("inexact") else []), True
        return [f"rank {self.gpu_global_rank}'s env, generators, logger and replay buffer ({why}): this rank starts "
                "new episodes from its fresh env and refills its replay buffer"], False

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None) -> dict:
        """Load a checkpoint; ``load_cfg=None`` restores everything it carries (an exact resume).

        ``load_cfg`` keys beyond TagaPPO's: "env", "rng", "logger" (the env's curriculum and episodes, the global
        generators, the logger's episode statistics); a missing key follows "iteration". Parts asked for that an
        older checkpoint lacks are printed in one note; so is an env of another size (its state is skipped).
        """
        if not os.path.isfile(path):
            raise FileNotFoundError(f"checkpoint not found: {path}")
        loaded = torch.load(path, weights_only=True, map_location=map_location)
        theirs = (loaded.get("infos") or {}).get("meta", {})
        for key in ("task", "variant"):
            if key in theirs and key in self.meta and theirs[key] != self.meta[key]:
                raise CheckpointMismatchError(
                    f"checkpoint {path} was trained with {key}='{theirs[key]}', this run uses {key}='{self.meta[key]}'"
                )
        full = load_cfg is None
        resume = full or bool(load_cfg.get("iteration"))
        self.episodes_restored = False
        notes: list[str] = []
        if "settings" in theirs and "settings" in self.meta and list(theirs["settings"]) != list(self.meta["settings"]):
            # train.py's --set values are not in the task's defaults: a resume without them trains on other numbers
            notes.append(f"the --set values: the checkpoint was trained with {list(theirs['settings'])}, this run "
                         f"uses {list(self.meta['settings'])}")
        own_state = True  # False on a rank > 0 without its resume part: its env, generators and logger stay as they are
        if not self.is_rank_zero:
            if resume:
                part_notes, own_state = self._read_rank_part(path, loaded, map_location)
                notes += part_notes
            else:  # weights only: rank 0's replay buffer stays out of this rank's
                loaded.pop("amp_replay_state", None)
        elif resume:
            notes += self._read_sidecar(path, loaded, map_location)
        try:
            load_iteration = self.alg.load(loaded, load_cfg, strict)
        except RuntimeError as e:
            raise CheckpointMismatchError(f"checkpoint {path} does not fit this model: {e}") from e
        notes += getattr(self.alg, "load_notes", [])
        if load_iteration:
            # the next iteration's index (rsl-rl's "iter" is the last finished one)
            self.logger.iterations_done = int(loaded.get("iterations_done", loaded["iter"] + 1))
            self.current_learning_iteration = self.logger.iterations_done
            if "iterations_done" not in loaded:
                notes.append(f"the count of finished iterations (continuing after iteration {loaded['iter']})")

        def wanted(key: str) -> bool:
            flag = (load_cfg or {}).get(key)
            return own_state and (resume if flag is None else bool(flag))

        if wanted("env"):
            notes += self._load_env_state(loaded.get("env_state"))
        if wanted("rng"):
            if "rng_state" in loaded:
                notes += set_global_rng_state(loaded["rng_state"])
            else:
                notes.append("global RNG states")
        if wanted("logger"):
            state = loaded.get("logger_state")
            if state is None:
                notes.append("the logger's episode statistics")
            elif tuple(state["cur_reward_sum"].shape) != (self.env.num_envs,):
                notes.append(f"the logger's episode statistics (saved for {state['cur_reward_sum'].shape[0]} envs)")
            else:
                self.logger.load_state_dict(state)
                if not self.episodes_restored:  # the episodes those running sums belong to are gone
                    self.logger.cur_reward_sum.zero_()
                    self.logger.cur_episode_length.zero_()
        if (loaded.get("infos") or {}).get("inexact") and resume:
            notes.append("an exact resume: the checkpoint was saved inside an iteration (interrupted)")
        if notes:
            print(f"checkpoint {path}: not restored:\n  - " + "\n  - ".join(notes))
        return loaded.get("infos")

    def _read_sidecar(self, path: str, loaded: dict, map_location: str | None) -> list[str]:
        """Put the sidecar's replay buffer and running episodes into ``loaded`` (if it is there and matches)."""
        ref = loaded.get("resume_file")
        if ref is None:
            return []
        side_path = os.path.join(os.path.dirname(os.path.abspath(path)), ref["name"])
        if not os.path.isfile(side_path):
            return [f"the running episodes and the replay buffer ({ref['name']} is not beside the checkpoint)"]
        side = torch.load(side_path, weights_only=True, map_location=map_location)
        if side.get("token") != ref["token"]:
            return [f"the running episodes and the replay buffer ({ref['name']} belongs to another save)"]
        if "amp_replay_state" in side:
            loaded["amp_replay_state"] = side["amp_replay_state"]
        if "env_episodes" in side and loaded.get("env_state") is not None:
            loaded["env_state"]["episodes"] = side["env_episodes"]
        return []

    def _load_env_state(self, state: dict | None) -> list[str]:
        if state is None:
            return ["the env's curriculum levels, episodes and generators (not in this checkpoint)"]
        if not hasattr(self.env, "load_state_dict"):
            return ["the env's state (this env has no load_state_dict)"]
        if state.get("num_envs") != self.env.num_envs:
            return [f"the env's curriculum levels, episodes and generators (saved for {state.get('num_envs')} envs, "
                    f"this run has {self.env.num_envs})"]
        notes = list(self.env.load_state_dict(state))
        self.episodes_restored = "episodes" in state
        return notes
