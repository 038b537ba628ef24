"""Where a policy fails on one curriculum level: per terrain type, how far its first episodes get and what ends them.

    python scripts/level_probe.py --checkpoint logs/g1_taga/<run>/model_1400.pt [--level 0] [--num_envs 40]
        [--command_vx 0.5] [--seconds 20] [--train-terminations] [--types beams gaps]

Every env starts on the training grid (the checkpoint's task, clean conditions: no observation noise,
randomisation, pushes or terrain perturbations) at ``--level``, on a column drawn at random (with ``--types``, on
the columns of those types in turn), with the fixed
command (v_x, 0, 0); the deterministic policy runs until each env's first episode ends. Per terrain type: the
envs, the share that lasted ``--seconds`` (time-out), the mean and range of the planar distance walked from the
spawn point, the mean time spent in the half metre before the course begins (``dwell_s``: the spawn pad's far
edge, where every pit starts), the pace over that half metre and beyond the course's start (``pad_pace``,
``course_pace``), how far the env ended behind the farthest point it reached (``retreat_m``), its largest distance
from the lane's centre line (``lateral_m``), the mean and RMS of its heading error over the episode's steps
(``heading_mean``, ``heading_rms`` [rad]; positive: turned left of the tile's heading), and the share of episodes
each termination ended (several can fire on one step). The curriculum
promotes an env that walked more than half a tile (4 m) and demotes one that walked less than half its
commanded distance (terrains.update_levels), so the table says which types hold a policy back.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.envs.mdp.terminations import TERMINATION_TABLE  # noqa: E402
from terrains.sub_terrains import SubTerrainCfg  # noqa: E402


class FirstEpisodes:
    """Each env's first episode in a probe: ``running`` (B,) True until it ends, ``flag(name)`` (B,) whether
    termination ``name`` was among those that ended it (several can fire on one step)."""

    def __init__(self, env: G1TagaEnv):
        self.running = torch.ones(env.num_envs, dtype=torch.bool)
        self._ended: dict[str, torch.Tensor] = {}
        original = env._log_episodes

        def record(ids, terms, unstable, log):  # the per-env termination flags of the envs being reset
            rows = ids.cpu()
            for k, v in terms.items():
                flags = self._ended.setdefault(k, torch.zeros(env.num_envs, dtype=torch.bool))
                flags[rows] |= v[ids].cpu() & self.running[rows]
            original(ids, terms, unstable, log)

        env._log_episodes = record

    def update(self, done: torch.Tensor) -> None:
        """After a step with the (B,) bool ``done``: the envs that ended stop running (in place)."""
        self.running &= ~done

    def flag(self, name: str) -> torch.Tensor:
        return self._ended.get(name, torch.zeros_like(self.running))


def probe_env(checkpoint: str, level: int, num_envs: int, command_vx: float, seconds: float, seed: int = 0,
              train_terminations: bool = False, types: tuple[str, ...] | None = None, settings=()):
    """(env, policy): the checkpoint's task env on the training grid in clean conditions, every env pinned on row
    ``level`` (on a column drawn at random, or, with ``types``, on the columns of those terrain types in turn), each
    env's command fixed to (command_vx, 0, 0), episodes of ``seconds``; and its deterministic policy.
    ``train_terminations`` applies the run's own env.terminations settings and its lane control; ``settings``
    (``SECTION.PATH=VALUE``) are applied after them."""
    run_settings = []
    if train_terminations:  # the run's own termination settings (its off_course / stalled windows) and lane control
        meta = (torch.load(checkpoint, weights_only=True, map_location="cpu").get("infos") or {}).get("meta", {})
        run_prefixes = ("env.terminations.", "env.commands.lane_gain")
        run_settings = [s for s in meta.get("settings", []) if s.startswith(run_prefixes)]
    factory, policy = load_policy(checkpoint, settings=[*run_settings, *settings])
    task = factory()
    task.env.terrain.kind = "grid"
    task.env.terrain.curriculum = True
    task.env.terrain.max_init_level = 0
    task.env.terminations.episode_length_s = seconds
    env = G1TagaEnv(task.env, num_envs=num_envs, seed=seed)
    try:
        if level >= env.terrain.num_rows:
            raise SystemExit(f"--level must be below the grid's {env.terrain.num_rows} levels")
        if types is not None:
            names = env.terrain.map.type_names
            cols = [c for c, t in enumerate(env.terrain.map.column_type) if names[t] in types]
            if not cols:
                raise SystemExit(f"no column of the grid has a type in {sorted(types)} (types: {sorted(set(names))})")
            env.cols[:] = torch.tensor([cols[i % len(cols)] for i in range(num_envs)], device=env.device)
        if level or types is not None:
            env.levels[:] = level
            env._reset_envs(torch.arange(num_envs, device=env.device))  # walked 0 of commanded 0: no level change
        env.set_commands(torch.tensor([[command_vx, 0.0, 0.0]]).repeat(num_envs, 1))
    except BaseException:
        env.close()
        raise
    return env, policy


DWELL_WINDOW_M = 0.5
"""The stretch before the course's start over which ``dwell_s`` and ``pad_pace`` are read [m]."""


def paces(walked: torch.Tensor, farthest: torch.Tensor, dwell: torch.Tensor, on_course: torch.Tensor,
          edge: float) -> tuple[float, float]:
    """(pad pace, course pace) [m/s] of the envs that reached the course (``farthest`` >= ``edge``): the mean of
    DWELL_WINDOW_M / ``dwell`` (time in that window before the edge) and of (``walked`` - ``edge``) / ``on_course``
    (time beyond the edge); NaN where none reached it. A retreat behind the edge gives a negative course pace."""
    reached = (farthest >= edge) & (dwell > 0) & (on_course > 0)
    if not reached.any():
        return float("nan"), float("nan")
    return float((DWELL_WINDOW_M / dwell[reached]).mean()), float(((walked - edge) / on_course)[reached].mean())


def probe(checkpoint: str, level: int, num_envs: int, command_vx: float, seconds: float, seed: int = 0,
          train_terminations: bool = False, types: tuple[str, ...] | None = None, settings=()) -> list[dict]:
    env, policy = probe_env(checkpoint, level, num_envs, command_vx, seconds, seed, train_terminations, types,
                            settings)
    edge = SubTerrainCfg().spawn_pad_length / 2  # from the spawn point to the course's start
    try:
        episodes = FirstEpisodes(env)
        first = episodes.running
        cols = env.cols.cpu().clone()
        levels = env.levels.cpu().clone()
        obs = env.get_observations()
        walked = torch.zeros(num_envs)
        farthest = torch.zeros(num_envs)
        dwell = torch.zeros(num_envs)
        on_course = torch.zeros(num_envs)  # time spent beyond the course's start [s]
        lateral = torch.zeros(num_envs)
        heading_sum = torch.zeros(num_envs)  # sum and sum of squares of the heading error over the first episode
        heading_sq = torch.zeros(num_envs)
        steps = torch.zeros(num_envs)
        steer = env.terrain.steer
        timed_out = torch.zeros(num_envs, dtype=torch.bool)
        with torch.inference_mode():
            for _ in range(env.max_episode_length + 1):
                before = env._episode_distances(torch.arange(num_envs, device=env.device))[0].cpu()
                obs, _, dones, extras = env.step(policy(obs))
                done = dones.cpu() > 0
                walked = torch.where(first, before, walked)
                farthest = torch.where(first, torch.maximum(farthest, before), farthest)
                dwell += (first & (before >= edge - DWELL_WINDOW_M) & (before < edge)).float() * env.dt
                on_course += (first & (before >= edge)).float() * env.dt
                if steer:
                    lateral = torch.where(first, torch.maximum(lateral, env._lane_offset().abs().cpu()), lateral)
                    err = env._heading_error(env._pelvis_quat).cpu() * first
                    heading_sum += err
                    heading_sq += err.square()
                steps += first.float()
                timed_out |= first & done & extras["time_outs"].cpu().bool()
                episodes.update(done)
                if not first.any():
                    break
    finally:
        env.close()
    names = env.terrain.map.type_names
    col_type = [names[i] for i in env.terrain.map.column_type]
    rows = []
    for name in sorted(set(col_type[c] for c in cols.tolist())):
        sel = torch.tensor([col_type[c] == name for c in cols.tolist()])
        w = walked[sel]
        pad_pace, course_pace = paces(w, farthest[sel], dwell[sel], on_course[sel], edge)
        row = {"type": name, "level": int(levels[sel][0]), "envs": int(sel.sum()),
               "lasted": float(timed_out[sel].float().mean()), "walked_mean": float(w.mean()),
               "walked_min": float(w.min()), "walked_max": float(w.max()),
               "dwell_s": float(dwell[sel].mean()),
               "pad_pace": pad_pace, "course_pace": course_pace,
               "retreat_m": float((farthest - walked)[sel].mean()), "lateral_m": float(lateral[sel].mean()),
               "heading_mean": float(heading_sum[sel].sum() / steps[sel].sum()),
               "heading_rms": float((heading_sq[sel].sum() / steps[sel].sum()).sqrt())}
        for k in TERMINATION_TABLE:
            if k != "time_out":
                row[k] = float(episodes.flag(k)[sel].float().mean())
        rows.append(row)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--level", type=int, default=0)
    p.add_argument("--num_envs", type=int, default=40)
    p.add_argument("--command_vx", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-terminations", dest="train_terminations", action="store_true",
                   help="apply the checkpoint's own env.terminations settings (e.g. off_course, stalled) and its lane control"
                        " (env.commands.lane_gain)")
    p.add_argument("--types", nargs="+", default=None,
                   help="put the envs on the columns of these terrain types in turn (default: a random column each)")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="a setting applied to the checkpoint's task (repeatable)")
    a = p.parse_args(argv)
    rows = probe(a.checkpoint, a.level, a.num_envs, a.command_vx, a.seconds, a.seed, a.train_terminations,
                 None if a.types is None else tuple(a.types), a.settings)
    keys = list(rows[0])
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r.values()))


if __name__ == "__main__":
    main()
