"""The batched MuJoCo env of the G1 and its task registry entry point."""

from __future__ import annotations


def make_env(task: str, num_envs: int, device: str = "cpu", seed: int = 0, stage: int = 1, **overrides):
    """Build the rsl-rl VecEnv of a registered task.

    Args:
        task: a name from taga.tasks.TASKS ('g1_taga', 'g1_mlp').
        num_envs: parallel envs, stepped together on all cores.
        device: torch device of the observation tensors.
        seed: seeds commands, resets and randomisation.
        stage: 1 (clean) or 2 (fine-tuning with randomisation).
        overrides: EnvCfg fields by name, nested as 'section__field' (e.g. terrain__kind='flat').
    """
    from taga.envs.g1_env import G1TagaEnv
    from taga.tasks import apply_overrides, get_task

    cfg = get_task(task, stage=stage).env
    apply_overrides(cfg, overrides)
    return G1TagaEnv(cfg, num_envs=num_envs, device=device, seed=seed)
