"""Task registry: a task is a factory returning the env config and the rsl-rl train config.

The train config is rsl-rl's plain dict; models and the algorithm are named by ``"module:Class"``
strings, so swapping them changes no runner code. The numbers of the paper's training table
(tab:training_hyperparameters) live in ``PpoCfg``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from taga.envs.config import EnvCfg, TerrainCfg


@dataclass(kw_only=True)
class PpoCfg:
    """PPO hyperparameters of tab:training_hyperparameters (stage-2 values in the *_stage2 fields)."""

    num_steps_per_env: int = 24
    """Rollout length (paper: 24)."""
    num_learning_epochs: int = 5
    """PPO epochs (paper: 5)."""
    num_mini_batches: int = 10
    """Mini-batches per epoch (paper: 10)."""
    learning_rate: float = 1.0e-3
    """Learning rate (paper: 1e-3)."""
    schedule: str = "adaptive"
    """Learning-rate schedule (paper: adaptive, on the KL divergence)."""
    desired_kl: float = 0.01
    """Target KL of the adaptive schedule (the paper does not give it; rsl-rl's default)."""
    kl_adapt: str = "minibatch"
    """When the adaptive schedule adapts: after every mini-batch (rsl-rl's rule) or once per 'update'
    (taga.algorithms.ppo: rsl-rl's per-mini-batch rule drives the rate to its floor in every update here)."""
    perception_lr_scale: float = 1.0
    """Step-size multiple of the TAGA actor's perception path (depth encoder, f_roi, point features, query
    projection, cross-attention) over the adaptive learning rate, in an optimiser group of its own (not in the
    paper: one rate for the network; 1.0 keeps that). The decoder spends the KL the adaptive rate allows, and the
    perception path got ~1 % of it (docs/results.md 2k-2m)."""
    gamma: float = 0.99
    """Discount factor (paper: 0.99)."""
    lam: float = 0.95
    """GAE lambda (paper: 0.95)."""
    clip_param: float = 0.2
    """PPO clipping coefficient (paper: 0.2)."""
    value_loss_coef: float = 1.0
    """Value loss coefficient c_v (paper: 1.0)."""
    entropy_coef: float = 0.005
    """Entropy coefficient c_e, stage 1 (paper: 0.005)."""
    entropy_coef_stage2: float = 0.002
    """Entropy coefficient c_e, stage 2 (paper: 0.002)."""
    max_grad_norm: float = 1.0
    """Gradient clipping norm (paper: 1.0)."""
    init_noise_std: float = 1.0
    """Initial action standard deviation of the Gaussian policy."""

    def algorithm_dict(self, stage: int) -> dict:
        return {
            "num_learning_epochs": self.num_learning_epochs,
            "num_mini_batches": self.num_mini_batches,
            "learning_rate": self.learning_rate,
            "schedule": self.schedule,
            "desired_kl": self.desired_kl,
            "kl_adapt": self.kl_adapt,
            "perception_lr_scale": self.perception_lr_scale,
            "gamma": self.gamma,
            "lam": self.lam,
            "clip_param": self.clip_param,
            "value_loss_coef": self.value_loss_coef,
            "entropy_coef": self.entropy_coef if stage == 1 else self.entropy_coef_stage2,
            "max_grad_norm": self.max_grad_norm,
            "use_clipped_value_loss": True,
        }


@dataclass(kw_only=True)
class TaskCfg:
    """A task: env config, train config (rsl-rl dict) and the actor variant it trains."""

    name: str
    """Registry name."""
    env: EnvCfg
    """The env."""
    train: dict
    """rsl-rl train config (OnPolicyRunner's train_cfg)."""
    variant: str = "mlp"
    """Actor variant: 'mlp', 'mlp_scan', 'taga', 'fullscan', 'inactive_gaze', 'hs_only' (checked on checkpoint load)."""
    ppo: PpoCfg = field(default_factory=PpoCfg)
    """PPO numbers the train dict was built from."""
    cpu_num_envs: int = 64
    """train.py's env count on a CPU (a 2-core laptop-sized machine)."""
    cpu_iterations: int = 1500
    """train.py's iteration count on a CPU."""


def _stage_env(env: EnvCfg, stage: int) -> EnvCfg:
    """Stage 2 (paper App. C.5): observation noise, depth degradation, dynamics randomisation, pushes and the terrain
    perturbations on."""
    env.stage = stage
    env.observations.noise = stage == 2
    env.domain_rand.enabled = stage == 2
    env.terrain.perturbation.enabled = stage == 2  # terrain perturbations (terrains.TerrainPerturbationCfg)
    return env


def _distribution(ppo: PpoCfg) -> dict:
    return {"class_name": "GaussianDistribution", "init_std": ppo.init_noise_std, "std_type": "scalar"}


def _train_dict(ppo: PpoCfg, stage: int, actor: dict, critic: dict, algorithm_class: str, extra_alg: dict, obs_groups: dict) -> dict:
    alg = {"class_name": algorithm_class, **ppo.algorithm_dict(stage), **extra_alg}
    return {
        "num_steps_per_env": ppo.num_steps_per_env,
        "save_interval": 50,
        "obs_groups": obs_groups,
        "actor": actor,
        "critic": critic,
        "algorithm": alg,
        "run_name": "",
        "logger": "tensorboard",
        "check_for_nan": True,
    }


G1_MLP_REWARD_WEIGHTS: dict[str, float] = {
    # task
    "alive": 0.5,
    "track_lin_vel": 2.0,
    "track_yaw_vel": 2.0,
    # gait clock (baseline terms)
    "gait_contact": 0.5,
    "swing_clearance": 1.0,
    # posture and joints
    "torso_ang_vel": -0.05,
    "pelvis_orientation": -1.0,
    "hip_deviation": -1.0,
    "arm_deviation": -0.05,
    "waist_deviation": -0.2,
    "joint_vel": -1.0e-3,
    "joint_acc": -2.5e-7,
    "joint_pos_limit": -5.0,
    "action_rate": -0.01,
    # contact
    "foot_slide": -0.2,
}
"""The blind baseline's reward (ours: the paper's model is TAGA, and its table under a 3.0 alive bonus makes
standing still the optimum at a CPU budget, docs/results.md). A small alive bonus, velocity tracking, a gait
clock that pays each foot whose contact matches its schedule and each foot scheduled in swing for lifting
toward an 8 cm sole height, and light regularisers."""


G1_TAGA_RECIPE_TERMS: dict[str, float] = {
    "forward_progress": -0.5,
}
"""Paper terms g1_taga's walking recipe adds to the blind baseline's table, at the paper's weights (App. C.2):
forward progress penalises v_x below 0.15 / 0 / -0.15 m/s while c_x > 0.3 m/s. Under the baseline's table alone,
a TAGA policy that walked on flat ground went back to standing on the terrain grid, with and without its style
reward: standing earned 80-90 % of walking's velocity-tracking reward there and never fell (docs/results.md,
"TAGA over the terrains" 2d-2f)."""


G1_TAGA_GAIT_WEIGHTS: dict[str, float] = {
    "swing_clearance": 10.0,
    "gait_contact": 2.0,
}
"""g1_taga's weights of the baseline's two gait-clock terms (the baseline's: 1.0 and 0.5). The TAGA policy's walk
grew out of stepping in place after a standing phase, and it shuffles: feet scheduled in swing lifted 2-7 mm
(median) where the blind baseline lifts 15 cm, 6.8-8.5 touchdowns per second against the clock's 2.5 and the
baseline's 2.4, steps of ~6 cm (``scripts/gait_probe.py``). So it cannot step over an edge or a 5 cm riser
whatever it sees: at a 0.10 m gap its feet stop at the edge and it pitches in. At the baseline's weights the
shuffle earned 5 % of the clearance term and about half of the contact-schedule term; at swing_clearance 3.0 the
clearance stayed at a few millimetres (docs/results.md, "TAGA over the terrains" 2i). At 10.0 and 2.0 the feet
rose (swing height median 3.1 cm, p90 8.3 cm at iteration 2330) but the steps stayed short: 7.2 touchdowns per
second, 0.11 s swings against the clock's 0.36 s. Half of the swings were one- or two-step taps: the heel lifts,
the toe drags (G1_TAGA_CLEARANCE_AT_LOWEST_POINT; docs/results.md 2j)."""


G1_TAGA_CLEARANCE_AT_LOWEST_POINT = True
"""g1_taga measures its swing clearance at each foot's lowest sole corner (``RewardParams.clearance_at_lowest_point``),
the baseline at the sole site. With the site the TAGA policy (iteration 2330) earned clearance with a tilted foot:
42 % of its scheduled-swing foot-steps had a toe or heel on the ground, the sole site up to 3.1 cm (p90) above it,
and half of its swings were taps of one or two policy steps; the step stayed ~7 cm long. At the lowest corner its
clearance halves (0.43 -> 0.22 of the target), the blind baseline's barely changes (0.92 -> 0.85). The paper's foot air time term at 10.0 (its table: 0.25) did not
lengthen the swings in 160 iterations (0.10 s) and the mean level fell 0.74 -> 0.51 (docs/results.md 2j)."""



G1_MLP_CPU_NUM_ENVS = 256
"""g1_mlp's CPU env count: at 256 envs physics is ~90 % of an env step on 2 cores (docs/results.md)."""
G1_MLP_CPU_ITERATIONS = 1500
"""g1_mlp's CPU iterations (9.2 M samples at 256 envs)."""
G1_MLP_SIGMA_OMEGA = 0.7
"""Yaw-tracking kernel width of the blind baseline [rad/s] (mjlab's sqrt(0.5)): with 0.5 the torso's yaw sway
within each step (~0.5 rad/s) saturated the kernel and the yaw command went unlearned (docs/results.md, r6)."""
G1_MLP_GAIT_SWING_AMPLITUDE = 0.25
"""Gait prior of the blind baseline [rad]: without it every recipe measured converged to standing still
(docs/results.md); with it the robot steps from the first iteration and learns balance and speed while stepping."""
G1_MLP_GAIT_PERIOD_S = 0.8
"""Gait-clock period of the blind baseline [s] (stance 55 %: a swing of 0.36 s)."""


def _walking_recipe_ppo() -> PpoCfg:
    """PPO numbers of the CPU recipe (docs/results.md): 4 mini-batches, entropy 0.01, initial std 0.5, and the
    learning rate adapted once per update (rsl-rl's per-mini-batch rule drives it to its floor here)."""
    return PpoCfg(num_mini_batches=4, entropy_coef=0.01, init_noise_std=0.5, kl_adapt="update")


def _apply_walking_recipe(env: EnvCfg) -> None:
    """The reward and gait clock that make a G1 learn to walk from scratch at a CPU budget (docs/results.md):
    G1_MLP_REWARD_WEIGHTS, the swing-leg gait prior on the clock, per-joint action scale, positive reward clip,
    the wider yaw kernel."""
    env.reward_weights = dict(G1_MLP_REWARD_WEIGHTS)
    env.gait_period_s = G1_MLP_GAIT_PERIOD_S
    env.gait_swing_amplitude = G1_MLP_GAIT_SWING_AMPLITUDE
    env.action_scale_by_effort = True
    env.only_positive_rewards = True
    env.rewards.sigma_omega = G1_MLP_SIGMA_OMEGA


def _mlp_net(class_name: str) -> dict:
    """A new dict of the MLP tasks' actor / critic network (g1_mlp, g1_mlp_scan)."""
    return {"class_name": class_name, "hidden_dims": [256, 128, 128], "activation": "elu", "obs_normalization": True}


def _plain_ppo() -> dict:
    """New TagaPPO kwargs with its TAGA objectives off: PPO with the KL schedule choice and the KL trace in the logs."""
    return {"amp_cfg": None, "cmoe_cfg": None, "roi_loss_coef": 0.0}


def g1_mlp(stage: int = 1, paper: bool = False) -> TaskCfg:
    """The foundation's baseline: rsl-rl MLP actor (proprio + gait clock: blind) and MLP critic (proprio +
    privileged), plain PPO, on flat ground by default (``--terrain grid`` puts it on the curriculum grid).

    Its recipe (reward, gait clock, per-joint action scale, 4 mini-batches) is ours, chosen by the experiments in
    docs/results.md; ``paper=True`` keeps the paper's reward table, action scale and PPO numbers, no clock."""
    ppo = PpoCfg() if paper else _walking_recipe_ppo()
    env = _stage_env(EnvCfg(terrain=TerrainCfg(kind="flat", curriculum=True)), stage)
    env.observations.depth = False
    env.observations.amp = False  # plain PPO: no discriminator reads the AMP descriptor
    env.observations.height_scan = False  # blind: nothing reads the scan (it still runs on non-level terrain)
    if not paper:
        _apply_walking_recipe(env)
    mlp = _mlp_net("rsl_rl.models:MLPModel")
    actor = {**mlp, "distribution_cfg": _distribution(ppo)}
    critic = dict(mlp)
    clock = [] if paper else ["gait"]
    groups = {"actor": ["proprio", *clock], "critic": ["proprio", *clock, "privileged"]}
    train = _train_dict(ppo, stage, actor, critic, "taga.algorithms.taga_ppo:TagaPPO", _plain_ppo(), groups)
    return TaskCfg(name="g1_mlp", env=env, train=train, variant="mlp", ppo=ppo,
                   cpu_num_envs=G1_MLP_CPU_NUM_ENVS, cpu_iterations=G1_MLP_CPU_ITERATIONS)


G1_TAGA_CPU_NUM_ENVS = 128
"""g1_taga's CPU env count: the PPO update costs about the same per sample from 64 envs up (docs/results.md), and
128 envs cover the 200 terrain tiles twice as densely as 64."""
G1_TAGA_CPU_ITERATIONS = 3000
"""g1_taga's CPU iterations (9.2 M samples at 128 envs; resume with --resume to go on)."""


def _terrain_env(stage: int, paper: bool) -> EnvCfg:
    """The env of the terrain tasks (g1_taga, g1_mlp_scan): the curriculum grid, and unless ``paper`` the walking
    recipe with g1_taga's terms (forward progress, the stronger gait-clock terms, clearance at the lowest point)."""
    env = _stage_env(EnvCfg(terrain=TerrainCfg(kind="grid", curriculum=True)), stage)
    if not paper:
        _apply_walking_recipe(env)
        env.reward_weights.update(G1_TAGA_RECIPE_TERMS)
        env.reward_weights.update(G1_TAGA_GAIT_WEIGHTS)
        env.rewards.clearance_at_lowest_point = G1_TAGA_CLEARANCE_AT_LOWEST_POINT
    return env


def g1_mlp_scan(stage: int = 1, paper: bool = False) -> TaskCfg:
    """A seeing MLP teacher on g1_taga's terrain env (not a task of the paper): rsl-rl MLP actor over proprio, the
    gait clock and the whole height scan flattened (taga.modules.scan_mlp), MLP critic over the same plus the
    privileged group, plain PPO (TagaPPO with AMP, CMoE and L_roi off), no depth and no symmetry augmentation.

    Its env is g1_taga's (the same reward, clock, curriculum and observations but depth), so its walk over the
    terrain can be distilled into the TAGA actor with scripts/distill_teacher.py; ``scripts/widen_mlp.py`` starts
    it from the blind baseline's walk (the scan's input columns at zero)."""
    ppo = PpoCfg() if paper else _walking_recipe_ppo()
    env = _terrain_env(stage, paper)
    env.observations.depth = False
    env.observations.amp = False
    mlp = _mlp_net("taga.modules.scan_mlp:ScanMLPModel")
    actor = {**mlp, "distribution_cfg": _distribution(ppo)}
    clock = [] if paper else ["gait"]
    # height_scan last: the blind baseline's inputs are a prefix, so widen_mlp.py can copy its weights
    groups = {"actor": ["proprio", *clock, "height_scan"], "critic": ["proprio", *clock, "privileged", "height_scan"]}
    train = _train_dict(ppo, stage, actor, dict(mlp), "taga.algorithms.taga_ppo:TagaPPO", _plain_ppo(), groups)
    return TaskCfg(name="g1_mlp_scan", env=env, train=train, variant="mlp_scan", ppo=ppo,
                   cpu_num_envs=G1_MLP_CPU_NUM_ENVS, cpu_iterations=G1_MLP_CPU_ITERATIONS)


def g1_taga(stage: int = 1, variant: str = "taga", amp: bool = True, paper: bool = False) -> TaskCfg:
    """TAGA on the curriculum terrain grid: TAGA actor, asymmetric critic, TagaPPO with AMP, CMoE, L_roi, symmetry.

    By default with the walking recipe the blind baseline needed to learn from scratch at a CPU budget (reward
    table, gait clock in the actor's and critic's inputs, PPO numbers: ``_apply_walking_recipe``); AMP, CMoE, the
    gaze loss, symmetry and the curriculum are all on. ``paper=True`` keeps the paper's reward table and PPO table
    and no clock."""
    ppo = PpoCfg() if paper else _walking_recipe_ppo()
    env = _terrain_env(stage, paper)
    env.observations.depth = variant != "hs_only"
    clock = [] if paper else ["gait"]
    actor_groups = ["proprio", *clock, "height_scan"] + (["depth"] if env.observations.depth else [])
    actor = {"class_name": "taga.modules.actor:TagaActor", "variant": variant, "obs_normalization": True,
             "distribution_cfg": _distribution(ppo)}
    critic = {"class_name": "taga.modules.critic:TagaCritic", "obs_normalization": True}
    groups = {"actor": actor_groups, "critic": ["privileged", "proprio", *clock, "height_scan"]}
    from taga.algorithms.cmoe import CmoeCfg
    from taga.algorithms.amp import AmpCfg

    extra = {
        "amp_cfg": AmpCfg().to_dict() if amp else None,
        "cmoe_cfg": CmoeCfg().to_dict(),
        "roi_loss_coef": 1.0,
        "symmetry_cfg": {
            "use_data_augmentation": True,
            "use_mirror_loss": False,
            "data_augmentation_func": "taga.algorithms.symmetry:g1_data_augmentation",
        },
    }
    train = _train_dict(ppo, stage, actor, critic, "taga.algorithms.taga_ppo:TagaPPO", extra, groups)
    return TaskCfg(name="g1_taga", env=env, train=train, variant=variant, ppo=ppo,
                   cpu_num_envs=G1_TAGA_CPU_NUM_ENVS, cpu_iterations=G1_TAGA_CPU_ITERATIONS)


TASKS: dict[str, Callable[..., TaskCfg]] = {
    "g1_taga": g1_taga,
    "g1_mlp": g1_mlp,
    "g1_mlp_scan": g1_mlp_scan,
}


def get_task(name: str, **kwargs) -> TaskCfg:
    if name not in TASKS:
        raise KeyError(f"unknown task '{name}'; known tasks: {sorted(TASKS)}")
    return TASKS[name](**kwargs)


POLICY_INTERFACE_SETTINGS = frozenset({
    "env.gait_period_s", "env.gait_period_from_reference", "env.gait_period_max_s", "env.gait_swing_amplitude",
    "env.action_scale", "env.action_scale_by_effort", "env.action_clip",
})
"""``--set`` keys that change what a trained policy sees or commands (its clock input and swing prior, the scale
from its actions to joint targets), not what it is trained for: a policy run without them meets inputs it never
saw. ``task_for_checkpoint`` applies a checkpoint's recorded ones, and train.py continues a checkpoint with the
recorded ones its own ``--set``s leave alone (``train.inherit_interface_settings``)."""


def setting_key(setting: str) -> str:
    """The ``SECTION.PATH`` of a ``--set`` setting ``SECTION.PATH=VALUE``."""
    return setting.split("=", 1)[0].strip()


def interface_settings(ckpt: dict) -> list[str]:
    """The policy-interface settings (POLICY_INTERFACE_SETTINGS) among a checkpoint's recorded ``--set``s, in order."""
    settings = ((ckpt.get("infos") or {}).get("meta", {})).get("settings", [])
    return [s for s in settings if setting_key(s) in POLICY_INTERFACE_SETTINGS]


def task_for_checkpoint(ckpt: dict, task_name: str | None = None) -> TaskCfg:
    """The task a checkpoint (a loaded dict) was trained with, from the metadata train.py records in it: its task,
    stage, variant and AMP, and its policy-interface settings (``interface_settings``); its other ``--set``s (the
    training's rewards, terminations, terrain shares) are left to the caller."""
    meta = (ckpt.get("infos") or {}).get("meta", {})
    name = task_name or meta.get("task", "g1_taga")
    kwargs = {"stage": meta.get("stage", 1)}
    if name == "g1_taga":
        kwargs["variant"] = meta.get("variant", "taga")
        kwargs["amp"] = "discriminator_state_dict" in ckpt or "amp_state_dict" in ckpt
    if meta.get("paper"):
        kwargs["paper"] = True
    task = get_task(name, **kwargs)
    for setting in interface_settings(ckpt):
        apply_setting(task, setting)
    return task


def apply_cli_settings(task: TaskCfg, settings) -> None:
    """Apply command-line ``--set`` settings in order (``apply_setting``); a bad one exits with its reason."""
    for setting in settings:
        try:
            apply_setting(task, setting)
        except (KeyError, ValueError) as e:
            raise SystemExit(f"--set {setting}: {e}") from None


def apply_setting(task: TaskCfg, setting: str) -> None:
    """Apply one ``--set`` setting ``SECTION.PATH=VALUE`` to a task (VALUE is a Python literal or a string).

    SECTION ``env``: an EnvCfg field (``env.rewards.sigma_v=0.25``, ``env.action_scale_by_effort=True``);
    ``reward``: one reward weight (``reward.alive=0.5``); ``alg``, ``actor``, ``critic``, ``train``: a key of the
    rsl-rl train dict's algorithm, actor or critic section or of its top level (``alg.num_mini_batches=4``,
    ``actor.distribution_cfg.init_std=0.5``, ``train.num_steps_per_env=48``). Unknown names raise.
    """
    import ast

    from taga.envs.mdp.rewards import reward_weights, term_function

    if "=" not in setting or "." not in setting.split("=", 1)[0]:
        raise ValueError(f"--set takes SECTION.PATH=VALUE, got '{setting}'")
    key, raw = setting.split("=", 1)
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw
    section, path = key.split(".", 1)
    if section == "env":
        apply_overrides(task.env, {path.replace(".", "__"): value})
    elif section == "reward":
        term_function(path)  # raises KeyError for an unknown term
        if task.env.reward_weights is None:
            task.env.reward_weights = reward_weights(task.env.stage)
        task.env.reward_weights[path] = float(value)
    elif section in ("alg", "actor", "critic", "train"):
        node = task.train if section == "train" else task.train[{"alg": "algorithm"}.get(section, section)]
        *parents, leaf = path.split(".")
        for p in parents:
            if not isinstance(node.get(p), dict):
                raise KeyError(f"unknown train-config section '{p}' in '{key}'")
            node = node[p]
        if leaf not in node:
            raise KeyError(f"unknown train-config key '{leaf}' in '{key}' (known: {sorted(node)})")
        node[leaf] = value
    else:
        raise KeyError(f"unknown --set section '{section}' (env, reward, alg, actor, critic, train)")


def apply_overrides(cfg, overrides: dict) -> None:
    """Set config fields by name; nested fields as 'section__field' (e.g. terrain__kind='grid')."""
    for key, value in overrides.items():
        obj = cfg
        parts = key.split("__")
        for p in parts[:-1]:
            if not hasattr(obj, p):
                raise KeyError(f"unknown config section '{p}' in override '{key}'")
            obj = getattr(obj, p)
        if not hasattr(obj, parts[-1]):
            raise KeyError(f"unknown config field '{parts[-1]}' in override '{key}'")
        setattr(obj, parts[-1], value)
