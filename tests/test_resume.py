"""Exact resume: N iterations, a checkpoint, a new env and runner, M more == N + M iterations straight.

Every run is tiny (4 envs, 6 steps per iteration, a 3 x 4 curriculum grid, 0.3 s episodes so that envs reset and
change level inside the test, an AMP replay buffer of 40 pairs so that it wraps). The code is deterministic on
the CPU with one torch thread, so the curves (every logged scalar but wall-clock ones), the final parameters and
optimiser states, the env and the generators are compared for equality, bit for bit.
"""

from __future__ import annotations

import os

import pytest
import torch
from rsl_rl.utils.log_writer import LogWriter

import train
from taga.envs.g1_env import G1TagaEnv
from taga.runner import CheckpointMismatchError, TagaRunner, TrainingStopped, resume_sidecar
from taga.tasks import apply_overrides, get_task
from _compare import same

N, M = 2, 2
"""Iterations before the checkpoint and after the resume."""


class Recorder(LogWriter):
    """A log writer that keeps every scalar in memory, by log dir (a resumed run adds to its first half's)."""

    runs: dict[str, dict[str, dict[int, float]]] = {}
    on_log: dict[str, object] = {}
    """Per log dir: a function called with the step of every scalar (to request a stop from inside learn)."""

    def __init__(self, log_dir: str) -> None:
        self.log_dir = log_dir
        self.scalars = Recorder.runs.setdefault(log_dir, {})

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        self.scalars.setdefault(tag, {})[int(global_step)] = float(scalar_value)
        hook = Recorder.on_log.get(self.log_dir)
        if hook is not None:
            hook(int(global_step))


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_task(name: str, stage: int = 1, **kwargs):
    task = get_task(name, stage=stage, **kwargs)
    apply_overrides(task.env, {"terrain__kind": "grid", "terrain__num_rows": 3, "terrain__num_cols": 4,
                               "terrain__curriculum": True, "terminations__episode_length_s": 0.3})
    task.train.update(num_steps_per_env=6, save_interval=1000, logger={"class_name": Recorder})
    # rsl-rl's per-mini-batch rule moves the learning rate within these few iterations, so its restore is tested
    task.train["algorithm"].update(num_learning_epochs=2, num_mini_batches=2, kl_adapt="minibatch")
    if task.train["algorithm"].get("amp_cfg"):
        task.train["algorithm"]["amp_cfg"]["replay_buffer_size"] = 40
    return task


def make_runner(name: str, log_dir: str | None, stage: int = 1, variant: str = "taga",
                env: G1TagaEnv | None = None) -> TagaRunner:
    task = tiny_task(name, stage) if variant == "taga" else tiny_task(name, stage, variant=variant)
    torch.manual_seed(0)
    env = env if env is not None else G1TagaEnv(task.env, num_envs=4, seed=0)
    meta = {"task": task.name, "variant": task.variant, "stage": stage}
    return TagaRunner(env, task.train, log_dir=log_dir, meta=meta)




def curves(log_dir: str) -> dict[str, dict[int, float]]:
    """Every recorded scalar but the wall-clock ones."""
    recorded = Recorder.runs[log_dir]
    return {tag: v for tag, v in recorded.items() if not tag.startswith("Perf/") and not tag.endswith("/time")}


def training_state(runner: TagaRunner) -> dict:
    alg = runner.alg.save()
    logger = {k: v for k, v in runner.logger.state_dict().items() if k != "tot_time"}  # wall-clock
    return {"alg": alg, "env": runner.env.state_dict(), "logger": logger,
            "iterations": runner.iterations_done, "torch_rng": torch.get_rng_state()}


def straight_and_resumed(tmp_path, name: str, stage: int = 1, stop_inside: bool = False):
    """N + M iterations straight, and N, a checkpoint, a new env and runner, M more: (the straight run's final
    training state, the resumed run's, the straight log dir, the split run's log dir, the checkpoint)."""
    a_dir, b_dir = str(tmp_path / "straight"), str(tmp_path / "split")
    a = make_runner(name, a_dir, stage)
    a.learn(N + M, init_at_random_ep_len=True)
    a_state = training_state(a)
    a.env.close()

    b = make_runner(name, b_dir, stage)
    if stop_inside:  # as train.py's Ctrl-C / SIGTERM: a stop requested during iteration N - 1
        Recorder.on_log[b_dir] = lambda step: b.request_stop() if step == N - 1 else None
        with pytest.raises(TrainingStopped):
            b.learn(100, init_at_random_ep_len=True)
        del Recorder.on_log[b_dir]
        ckpt = os.path.join(b_dir, f"model_{N - 1}.pt")
        b.save(ckpt)
    else:
        b.learn(N, init_at_random_ep_len=True)
        ckpt = os.path.join(b_dir, f"model_{N - 1}.pt")
    assert b.iterations_done == N
    b.env.close()
    del b

    c = make_runner(name, b_dir, stage)  # a new env and runner, as a new process builds them
    torch.manual_seed(123)  # whatever the new process's generators hold: the checkpoint's replace them
    c.load(ckpt)
    assert c.current_learning_iteration == N
    c.learn(M, init_at_random_ep_len=True)  # train.py's call: the restored episode clocks are kept
    c_state = training_state(c)
    c.env.close()
    return a_state, c_state, a_dir, b_dir, ckpt


def test_g1_taga_resume_is_bit_exact(tmp_path):
    a, c, a_dir, b_dir, ckpt = straight_and_resumed(tmp_path, "g1_taga")
    ca, cb = curves(a_dir), curves(b_dir)
    same(ca, cb)
    # the compared curves hold every objective's loss, the learning rate, rewards and curriculum levels, over all
    # N + M iterations, and the learning rate moves
    for tag in ("Loss/surrogate", "Loss/amp_disc", "Loss/con", "Loss/roi", "Loss/learning_rate", "Loss/symmetry",
                "Train/mean_reward", "Curriculum/terrain_level"):
        assert tag in ca, tag
    assert sorted(ca["Loss/surrogate"]) == list(range(N + M))
    assert len(set(ca["Loss/learning_rate"].values())) > 1
    same(a, c)  # parameters, normalisers, optimisers, learning rate, CMoE, discriminator, env, logger, RNG
    assert a["alg"]["learning_rate"] == c["alg"]["learning_rate"]
    # the checkpoint's parts: normalisers in the state dicts, the replay buffer (wrapped) in the sidecar
    saved = torch.load(ckpt, weights_only=True)
    side = torch.load(resume_sidecar(ckpt), weights_only=True)
    assert "obs_normalizer._mean" in saved["actor_state_dict"] and "obs_normalizer.count" in saved["critic_state_dict"]
    assert "normalizer._mean" in saved["discriminator_state_dict"] and "prototypes" in saved["cmoe_state_dict"]
    assert saved["iterations_done"] == N and saved["iter"] == N - 1
    replay = side["amp_replay_state"]
    assert replay["size"] == replay["capacity"] == 40 and 0 < replay["ptr"] < 40
    assert "mj_state" in side["env_episodes"] and "episodes" not in saved["env_state"]
    # the curriculum moved after the checkpoint (0.3 s episodes: walking too little demotes), so the resumed run
    # had to continue from the saved levels, episode clocks and commands to match
    assert not torch.equal(saved["env_state"]["curriculum"]["levels"], a["env"]["curriculum"]["levels"])


def test_g1_mlp_stage2_resume_after_a_stop_request_is_bit_exact(tmp_path):
    """The blind baseline at stage 2 (dynamics randomisation, motor delays, pushes, observation noise), its
    first half stopped from inside ``learn`` as train.py's signal handler does, with the per-update KL schedule."""
    a, c, a_dir, b_dir, _ = straight_and_resumed(tmp_path, "g1_mlp", stage=2, stop_inside=True)
    same(curves(a_dir), curves(b_dir))
    same(a, c)
    assert "dr" in a["env"]["episodes"] and "obs_noise" in a["env"]["episodes"]
    assert "body_mass" in a["env"]["episodes"]["model_fields"]  # the payload: a per-env model field


def test_old_checkpoints_load_with_a_note_and_other_variants_fail(tmp_path, capsys):
    d = str(tmp_path / "run")
    r = make_runner("g1_taga", d)
    r.learn(1, init_at_random_ep_len=True)
    ckpt = os.path.join(d, "model_0.pt")
    saved = torch.load(ckpt, weights_only=True)
    old = {k: v for k, v in saved.items() if k in ("actor_state_dict", "critic_state_dict", "optimizer_state_dict",
                                                   "cmoe_state_dict", "discriminator_state_dict",
                                                   "disc_optimizer_state_dict", "iter", "infos")}
    old_path = str(tmp_path / "old.pt")
    torch.save(old, old_path)

    fresh = make_runner("g1_taga", None, env=r.env)  # loads without env state: the env is not touched
    capsys.readouterr()
    fresh.load(old_path)
    out = capsys.readouterr().out
    for part in ("not restored", "learning_rate", "AMP replay buffer", "count of finished iterations",
                 "curriculum levels", "global RNG states", "episode statistics"):
        assert part in out, part
    assert fresh.current_learning_iteration == 1  # after iteration 0
    same(fresh.alg.actor.state_dict(), r.alg.actor.state_dict())

    # stage-2 fine-tuning (train.py's STAGE2_LOAD_CFG): the weights, optimiser moments and learning rate; a new
    # iteration count, curriculum, episodes and replay buffer
    from train import STAGE2_LOAD_CFG

    tune = make_runner("g1_taga", None, env=r.env)
    start_levels = tune.env.levels.clone()
    tune.load(ckpt, load_cfg=dict(STAGE2_LOAD_CFG))
    assert tune.current_learning_iteration == 0 and tune.iterations_done == 0
    assert torch.equal(tune.env.levels, start_levels) and tune.alg.learning_rate == r.alg.learning_rate
    assert len(tune.alg.amp_replay) == 0
    same(tune.alg.optimizer.state_dict(), r.alg.optimizer.state_dict())
    same(tune.alg.actor.state_dict(), r.alg.actor.state_dict())
    # weights only (across variants): a fresh optimiser and the initial rate
    bare = make_runner("g1_taga", None, env=r.env)
    start_lr = bare.alg.learning_rate
    bare.load(ckpt, load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False, "rnd": False})
    assert bare.alg.learning_rate == start_lr and not bare.alg.optimizer.state_dict()["state"]

    other = make_runner("g1_taga", None, variant="fullscan", env=r.env)
    with pytest.raises(CheckpointMismatchError, match="variant='taga'.*variant='fullscan'"):
        other.load(ckpt)

    # a runner keeps the sidecar of its newest checkpoint only
    newer = str(tmp_path / "run" / "model_7.pt")
    r.save(newer)
    assert os.path.exists(resume_sidecar(newer)) and not os.path.exists(resume_sidecar(ckpt))
    # an env state that does not fit is refused before anything changes
    bad = r.env.state_dict()
    bad["episodes"]["actions"] = bad["episodes"]["actions"][:, :5]
    before = r.env.state_dict()
    with pytest.raises(ValueError, match="env state actions"):
        r.env.load_state_dict(bad)
    same(before, r.env.state_dict())

    # an interrupted save (inside a step): the curriculum comes back, the episodes start anew
    inexact = str(tmp_path / "model_1_interrupted.pt")
    r.save(inexact, exact=False)
    assert not os.path.exists(resume_sidecar(inexact))
    saved_levels, saved_cols = r.env.levels.clone(), r.env.cols.clone()
    r.env.levels = (saved_levels + 1) % 3
    capsys.readouterr()
    fresh.load(inexact)
    out = capsys.readouterr().out
    assert "running episodes" in out and "saved inside an iteration" in out and "AMP replay buffer" in out
    assert torch.equal(r.env.levels, saved_levels) and torch.equal(r.env.cols, saved_cols)
    assert bool((r.env.sim_steps == 0).all()) and not fresh.episodes_restored
    r.env.close()


def test_the_shipped_checkpoint_loads_with_a_note(capsys):
    """checkpoints/g1_mlp_flat.pt predates the resume state: it loads, and the note lists what it lacks."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints", "g1_mlp_flat.pt")
    runner = make_runner("g1_mlp", None)
    capsys.readouterr()
    runner.load(path)
    out = capsys.readouterr().out
    assert "not restored" in out and "learning_rate" in out and "curriculum levels" in out
    assert runner.current_learning_iteration == torch.load(path, weights_only=True)["iter"] + 1
    runner.env.close()


# Tensors of the env that are no episode state: constants of the config and model, views of saved buffers, and
# buffers rebuilt from saved ones. Every other tensor attribute must be in the env's state_dict.
ENV_CONSTANTS = {"_acc_sensor_cols", "_col_type", "_flat_gate_idx", "_ones", "_prior", "_term_scale", "action_scale", "dq_max",
                 "q0", "q_limits", "qpos_j", "tau_max"}
ENV_SAVED_ELSEWHERE = {"_ddq_view": "fd_history", "depth_buf": "depth", "_depth_held": "depth", "scan_buf": "scan",
                       "_scan_held": "scan", "_episode_sums": "episode_sums", "levels": "curriculum", "cols": "curriculum"}


@pytest.mark.parametrize("stage", [1, 2])
def test_every_env_tensor_is_saved_or_constant(stage):
    task = tiny_task("g1_taga", stage)
    env = G1TagaEnv(task.env, num_envs=2, seed=0)
    state = env.state_dict()
    tensors = {k for k, v in vars(env).items() if isinstance(v, torch.Tensor)}
    unsaved = tensors - ENV_CONSTANTS - set(ENV_SAVED_ELSEWHERE) - set(env._EPISODE_TENSORS) - set(env._BUILD_OUTPUTS)
    assert not unsaved, f"env tensors neither in G1TagaEnv.state_dict nor declared constant: {sorted(unsaved)}"
    expected = set(ENV_SAVED_ELSEWHERE.values()) - {"curriculum"} - ({"depth"} if env.depth_cam is None else set())
    assert expected <= set(state["episodes"])
    assert ("dr" in state["episodes"]) == (stage == 2) == ("obs_noise" in state["episodes"])
    env.close()


def test_train_py_resumes_in_the_same_log_dir(tmp_path):
    d = str(tmp_path / "run")
    common = ["--task", "g1_mlp", "--num_envs", "2", "--max_iterations", "1", "--terrain", "flat", "--device", "cpu",
              "--set", "train.num_steps_per_env=4"]
    train.main(common + ["--log_dir", d])
    train.main(common + ["--resume", "--log_dir", d])
    ckpt = torch.load(os.path.join(d, "model_1.pt"), weights_only=True)
    assert ckpt["iterations_done"] == 2 and ckpt["iter"] == 1
    assert len([f for f in os.listdir(d) if f.startswith("events.out")]) == 2  # both sessions log into d
    with pytest.raises(SystemExit, match="stage-1 checkpoint"):
        train.main(common + ["--resume", "--log_dir", d, "--stage", "2"])
    with pytest.raises(SystemExit, match="needs --checkpoint or the --log_dir"):
        train.main(common + ["--resume"])
    assert train.newest_checkpoint(d).endswith("model_1.pt")


def test_a_resume_with_other_set_values_says_so(tmp_path, capsys):
    d = str(tmp_path / "run")
    r = make_runner("g1_taga", d)
    r.meta["settings"] = ["reward.swing_clearance=3.0"]  # as train.py records its --set values
    r.learn(1, init_at_random_ep_len=True)
    ckpt = os.path.join(d, "model_0.pt")
    assert torch.load(ckpt, weights_only=True)["infos"]["meta"]["settings"] == ["reward.swing_clearance=3.0"]
    same_sets = make_runner("g1_taga", None, env=r.env)
    same_sets.meta["settings"] = ["reward.swing_clearance=3.0"]
    capsys.readouterr()
    same_sets.load(ckpt)
    assert "--set values" not in capsys.readouterr().out
    other = make_runner("g1_taga", None, env=r.env)
    other.meta["settings"] = []
    other.load(ckpt)
    out = capsys.readouterr().out
    assert "--set values: the checkpoint was trained with ['reward.swing_clearance=3.0'], this run uses []" in out
