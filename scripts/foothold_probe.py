"""Where the feet land on the pit courses: how much of the sole has ground under it at each touchdown, and the
step across the first trench of a gap tile.

    python scripts/foothold_probe.py --checkpoint <ckpt> [--level 2] [--num_envs 60] [--command_vx 0.5]
        [--seconds 20] [--types gaps,stepping_stones,beams] [--train-terminations]

Every env starts on ``--level`` of the training grid, on the columns of ``--types`` in turn, in clean conditions,
with the fixed command (v_x, 0, 0), and the deterministic policy runs each env's first episode (the set-up of
scripts/level_probe.py). At every touchdown (a foot's contact flag rising) the probe lays the sole's footprint on
the heightmap: the two heel-to-toe capsules of taga.envs.robot, SOLE_LENGTH long, around the foot site,
turned by the foot's yaw (taga.envs.footholds, the footprint the reward term foot_edge reads). The touchdown's
support is the share of those points over ground no more than SUPPORT_DROP below the site (the site lies at the
sole's underside).

Per type: the touchdowns, their mean support, the share with less than 3/4 of the sole supported (``marginal``),
and over the episodes a fall (low height) or a shin / knee contact (illegal contact) ended, the mean support of
the last touchdown before the end (``last_support_failed``).

Gaps only, for the first trench of each episode (read from the lane's height profile at the spawn): its width;
the crossing step, the first touchdown of a foot past the trench's near edge; where the other foot stood then
(``stance_before_edge_m``: the near edge minus its site's progress); where the crossing foot landed against the
far edge (``landing_past_far_m``: its site's progress minus the far edge; the whole sole is beyond at
SOLE_LENGTH / 2); the share of those landings with the whole sole beyond (``landed_clear``), and the share of
the crossing steps after which the pelvis got half a metre past the far edge (``crossed``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from level_probe import FirstEpisodes, probe_env  # noqa: E402
from taga.common.math import yaw_from_quat  # noqa: E402
from taga.envs.footholds import sole_points  # noqa: E402
from taga.envs.footholds import sole_support as sole_support_t  # noqa: E402
from taga.envs.mdp.rewards import RewardParams  # noqa: E402
from terrains.grid import PIT_TYPES  # noqa: E402

_REWARD_PARAMS = RewardParams()
SOLE_LENGTH = 2 * _REWARD_PARAMS.sole_half_length
"""Heel-to-toe length of the sole footprint [m] (RewardParams.sole_half_length about the foot site)."""
SUPPORT_DROP = _REWARD_PARAMS.foot_edge_drop
"""A sole point is supported where the ground under it lies no more than this below the foot site [m] (the
reward term foot_edge's threshold)."""
PIT_DROP = 0.3
"""A lane cell belongs to a trench where its ground lies more than this below the tile's origin height [m]."""
CLEAR_PAST_M = 0.5
"""``crossed``: the pelvis got this far past the trench's far edge [m]."""

_SOLE = sole_points(_REWARD_PARAMS.sole_half_length, _REWARD_PARAMS.sole_half_width)


def sole_support(site_xyz: np.ndarray, yaw: np.ndarray, height_at) -> np.ndarray:
    """(N,) share of each sole's footprint points over ground no more than SUPPORT_DROP below its site
    (taga.envs.footholds.sole_support, the function the reward term foot_edge uses). ``site_xyz`` (N, 3) world
    foot sites, ``yaw`` (N,) foot yaws [rad], ``height_at(x, y)`` the terrain height (numpy)."""
    def lookup(xy: torch.Tensor) -> torch.Tensor:
        xy = xy.double().numpy()
        return torch.as_tensor(np.asarray(height_at(xy[..., 0], xy[..., 1]), dtype=np.float64))

    return sole_support_t(torch.as_tensor(site_xyz, dtype=torch.float64), torch.as_tensor(yaw, dtype=torch.float64),
                          lookup, _SOLE.double(), SUPPORT_DROP).numpy()


def first_trench(progress: np.ndarray, heights: np.ndarray, origin_height: float) -> tuple[float, float] | None:
    """(near, far) progress [m] of the first trench along a lane profile sampled at ``progress`` (ascending, from
    the spawn point), or None when the lane has none."""
    pit = heights < origin_height - PIT_DROP
    start = np.flatnonzero(pit & (progress > 0.0))
    if start.size == 0:
        return None
    i = start[0]
    after = np.flatnonzero(~pit[i:])
    if after.size == 0:
        return None
    step = progress[1] - progress[0]
    return float(progress[i] - step / 2), float(progress[i + after[0]] - step / 2)


def probe(checkpoint: str, level: int, num_envs: int, command_vx: float, seconds: float, seed: int = 0,
          types: tuple[str, ...] = PIT_TYPES, train_terminations: bool = False, settings=()) -> list[dict]:
    env, policy = probe_env(checkpoint, level, num_envs, command_vx, seconds, seed, train_terminations, types,
                            settings)
    hm = env.terrain.map
    names = hm.type_names
    col_type = [names[hm.column_type[c]] for c in env.cols.cpu().tolist()]
    cell = hm.cell_size
    lane = np.arange(-1.0, hm.tile_size[0], cell / 2)
    B = num_envs
    try:
        spawn = env.spawn_pos[:, :2].cpu().numpy().astype(np.float64)
        heading = env.target_heading.cpu().numpy().astype(np.float64)
        origin_h = env.tile_origin_height.cpu().numpy()
        trench = [first_trench(lane, hm.height_at(spawn[i, 0] + lane * math.cos(heading[i]),
                                                  spawn[i, 1] + lane * math.sin(heading[i])), origin_h[i])
                  if col_type[i] == "gaps" else None for i in range(B)]
        direction = np.stack([np.cos(heading), np.sin(heading)], -1)
        episodes = FirstEpisodes(env)
        supports: list[list[float]] = [[] for _ in range(B)]
        last_support = np.full(B, np.nan)
        last_td = np.full((B, 2), np.nan)  # each foot's last touchdown progress
        crossing = [None] * B  # (stance progress, landing progress)
        farthest = np.full(B, -np.inf)
        contact = env._state.foot_contact.cpu().numpy().copy()
        obs = env.get_observations()
        with torch.inference_mode():
            for _ in range(env.max_episode_length + 1):
                obs, _, dones, _ = env.step(policy(obs))
                done = dones.cpu() > 0
                live = (episodes.running & ~done).numpy()
                s = env._state
                now = s.foot_contact.cpu().numpy()
                pelvis = env._pelvis_pos[:, :2].cpu().numpy()
                farthest = np.where(live, np.maximum(farthest, ((pelvis - spawn) * direction).sum(-1)), farthest)
                down = live[:, None] & now & ~contact
                if down.any():
                    env_i, foot_i = np.nonzero(down)
                    site = s.foot_pos.cpu().numpy()[env_i, foot_i].astype(np.float64)
                    yaw = yaw_from_quat(torch.as_tensor(env.np_xquat[env_i, np.asarray(env.idx.feet)[foot_i]])).numpy()
                    sup = sole_support(site, yaw, hm.height_at)
                    prog = ((site[:, :2] - spawn[env_i]) * direction[env_i]).sum(-1)
                    for e, f, a, p in zip(env_i.tolist(), foot_i.tolist(), sup.tolist(), prog.tolist()):
                        supports[e].append(a)
                        last_support[e] = a
                        if trench[e] is not None and crossing[e] is None and p > trench[e][0]:
                            crossing[e] = (last_td[e, 1 - f], p)
                        last_td[e, f] = p
                contact = now.copy()
                episodes.update(done)
                if not episodes.running.any():
                    break
    finally:
        env.close()
    failed = (episodes.flag("low_height") | episodes.flag("illegal_contact")).numpy()
    rows = []
    for name in sorted(set(col_type)):
        sel = [i for i in range(B) if col_type[i] == name]
        tds = np.array([a for i in sel for a in supports[i]])
        fail_sup = last_support[[i for i in sel if failed[i]]]
        row = {"type": name, "level": level, "envs": len(sel), "touchdowns": int(tds.size),
               "support_mean": float(tds.mean()) if tds.size else math.nan,
               "marginal": float((tds < 0.75).mean()) if tds.size else math.nan,
               "failed": float(failed[sel].mean()),
               "last_support_failed": float(np.nanmean(fail_sup)) if np.isfinite(fail_sup).any() else math.nan}
        if name == "gaps":
            with_trench = [i for i in sel if trench[i] is not None]
            row["gap_width_m"] = float(np.mean([trench[i][1] - trench[i][0] for i in with_trench])) if with_trench else math.nan
            tried = [i for i in with_trench if crossing[i] is not None]
            stance = np.array([trench[i][0] - crossing[i][0] for i in tried])
            landing = np.array([crossing[i][1] - trench[i][1] for i in tried])
            row.update(attempts=len(tried),
                       stance_before_edge_m=float(np.nanmean(stance)) if np.isfinite(stance).any() else math.nan,
                       landing_past_far_m=float(landing.mean()) if tried else math.nan,
                       landed_clear=float((landing >= SOLE_LENGTH / 2).mean()) if tried else math.nan,
                       crossed=float(np.mean([farthest[i] > trench[i][1] + CLEAR_PAST_M for i in tried])) if tried else math.nan)
        rows.append(row)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--level", type=int, default=2)
    p.add_argument("--num_envs", type=int, default=60)
    p.add_argument("--command_vx", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--types", default=",".join(PIT_TYPES), help="comma-separated terrain types (default: the pit types)")
    p.add_argument("--train-terminations", dest="train_terminations", action="store_true",
                   help="apply the checkpoint's own env.terminations settings and its lane control")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="a setting applied to the checkpoint's task (repeatable)")
    a = p.parse_args(argv)
    rows = probe(a.checkpoint, a.level, a.num_envs, a.command_vx, a.seconds, a.seed,
                 tuple(t for t in a.types.split(",") if t), a.train_terminations, a.settings)
    for r in rows:
        print(" | ".join(f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()))


if __name__ == "__main__":
    main()
