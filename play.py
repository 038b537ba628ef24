"""Run a trained policy; record env 0 with rerun (meshes, terrain, scan, gaze, velocity, gates, depth) and/or
render it offscreen to a video.

    python play.py --checkpoint <.pt> [--steps 500] [--out play.rrd] [--live]
    python play.py --checkpoint checkpoints/g1_mlp_flat.pt --num_envs 1 --steps 350 \\
        --command 0:0.6,0,0 --command 3:0.5,0,0.6 --video docs/g1_mlp_flat.mp4 --video docs/g1_mlp_flat.gif
    python play.py --checkpoint <g1_taga .pt> --terrain grid --video taga.mp4 --video-overlay

``--command T:VX,VY,YAW`` (repeatable) fixes every env's command from T seconds on (heading control off);
without it the env samples commands as in training. ``--video`` renders with MuJoCo's offscreen renderer
(MUJOCO_GL=egl by default without a display, or osmesa; scripts/setup_video.sh installs the system libraries)
at ``--video-fps`` frames per simulated second; ``--video-overlay`` draws the scan points and the gaze ROI in.
See docs/play.md.
"""

from __future__ import annotations

import argparse
import os
import time

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is first imported (below)

import numpy as np  # noqa: E402
import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import TASKS, apply_cli_settings, apply_overrides, task_for_checkpoint  # noqa: E402


def parse_schedule(items: list[str] | None) -> list[tuple[float, tuple[float, float, float]]]:
    """``["T:VX,VY,YAW", ...]`` -> [(T, (vx, vy, yaw)), ...] sorted by T; the first entry is moved to T = 0."""
    out = []
    for item in items or []:
        try:
            t, vals = item.split(":", 1) if ":" in item else ("0", item)
            v = tuple(float(x) for x in vals.split(","))
            if len(v) != 3:
                raise ValueError
            out.append((float(t), v))
        except ValueError:
            raise SystemExit(f"--command wants T:VX,VY,YAW (seconds, m/s, m/s, rad/s), got '{item}'") from None
    out.sort(key=lambda e: e[0])
    if out:
        out[0] = (0.0, out[0][1])
    return out


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--video-size wants WIDTHxHEIGHT, e.g. 640x360, got '{text}'") from None
    if w < 16 or h < 16:
        raise SystemExit(f"--video-size {text} is too small")
    return w, h


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--task", default=None, choices=sorted(TASKS), help="default: the checkpoint's task")
    p.add_argument("--num_envs", type=int, default=4)
    p.add_argument("--steps", type=int, default=500, help="policy steps (50 per second)")
    p.add_argument("--terrain", default=None, help="flat, rough, grid or eval:<set>")
    p.add_argument("--out", default="play.rrd", help="rerun recording to write")
    p.add_argument("--no-rrd", action="store_true", help="write no rerun recording (e.g. only a video)")
    p.add_argument("--live", action="store_true", help="also stream to a rerun viewer (spawns one)")
    p.add_argument("--command", action="append", default=None, metavar="T:VX,VY,YAW",
                   help="from T seconds on, command (v_x, v_y, yaw rate) for every env (repeatable)")
    p.add_argument("--video", action="append", default=None, metavar="PATH",
                   help="render env 0 offscreen to this .mp4 or .gif (repeatable: one rollout, several files)")
    p.add_argument("--video-size", default="640x360", help="WIDTHxHEIGHT of the rendered frames")
    p.add_argument("--video-fps", type=float, default=30.0)
    p.add_argument("--video-overlay", action="store_true", help="draw the scan points and the gaze ROI in the video")
    p.add_argument("--gif-width", type=int, default=320, help="width of a .gif (frames are scaled down)")
    p.add_argument("--gif-fps", type=float, default=15.0)
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="override a config value, e.g. env.terrain.num_rows=2 (repeatable; see taga.tasks.apply_setting)")
    p.add_argument("--export", default=None, help="folder to export the actor to (ONNX + TorchScript)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.steps < 1:
        raise SystemExit(f"--steps must be >= 1, got {args.steps}")
    if not os.path.isfile(args.checkpoint):
        raise SystemExit(f"checkpoint not found: {args.checkpoint}")
    schedule = parse_schedule(args.command)
    size = parse_size(args.video_size)
    for path in args.video or []:
        if os.path.splitext(path)[1].lower() not in (".mp4", ".gif"):
            raise SystemExit(f"--video must end in .mp4 or .gif, got {path}")
    write_rrd = not args.no_rrd
    if not write_rrd and not args.video and not args.export:
        raise SystemExit("--no-rrd without --video or --export has nothing to write")

    ckpt = torch.load(args.checkpoint, weights_only=True, map_location="cpu")
    task = task_for_checkpoint(ckpt, args.task)
    if args.terrain:
        apply_overrides(task.env, {"terrain__kind": args.terrain})
    apply_cli_settings(task, args.settings)
    if schedule:
        task.env.commands.heading_control = False
    dt = task.env.robot.timestep * task.env.decimation  # one policy step
    task.env.terminations.episode_length_s = max(task.env.terminations.episode_length_s, args.steps * dt + 1.0)
    env = G1TagaEnv(task.env, num_envs=args.num_envs, seed=args.seed)
    runner = TagaRunner(env, task.train, log_dir=None, device="cpu", meta={"task": task.name, "variant": task.variant})
    runner.load(args.checkpoint, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    policy = runner.get_inference_policy("cpu")
    if args.export:
        from taga.modules.export import export_actor

        export_actor(policy, args.export)
        print(f"exported to {args.export}")

    from taga.render import take_snapshot

    logger = None
    if write_rrd:
        import rerun as rr

        from taga.viz import RolloutLogger, blueprint, framing

        has_gaze = hasattr(policy, "inspect") and "height_scan" in env.get_observations().keys()
        # A file-only recording batches rows for seconds: each step's rows would otherwise become chunks of 1-2 rows
        # (the loop is slow), thousands of them, and the viewer ingests those slowly (the web viewer for minutes).
        batching = None if args.live else rr.ChunkBatcherConfig(flush_tick=10.0, flush_num_bytes=64 << 20, flush_num_rows=8192)
        rec = rr.RecordingStream("taga_play", make_default=True, batcher_config=batching)
        heading = float(env.target_heading[0])
        has_depth = "depth" in env.get_observations().keys()
        layout = blueprint(has_gaze, has_depth, *framing(env.np_qpos[:1, :3], heading))
        if args.live:
            rec.spawn(connect=False)  # a viewer process; the recording goes to it and to the file
            rec.set_sinks(rr.GrpcSink(), rr.FileSink(args.out), default_blueprint=layout)
        else:
            rec.save(args.out, default_blueprint=layout)
        logger = RolloutLogger(env, 0, actor=policy)
    renderer, writers = None, []
    if args.video:
        from taga.render import RenderCfg, RolloutRenderer, VideoWriter

        cfg = RenderCfg(width=size[0], height=size[1], fps=args.video_fps, overlay=args.video_overlay)
        renderer = RolloutRenderer(env, cfg)
        writers = [VideoWriter(path, args.video_fps, gif_width=args.gif_width, gif_fps=args.gif_fps) for path in args.video]

    def scheduled(t: float):
        cmd = [c for t0, c in schedule if t0 <= t + 1e-9][-1]
        return torch.tensor(cmd, dtype=torch.float32).expand(env.num_envs, 3)

    if schedule:
        env.set_commands(scheduled(0.0))
    obs = env.get_observations()
    t0 = time.perf_counter()
    render_s = 0.0
    with torch.inference_mode():
        for step in range(args.steps):
            t = step * env.dt
            if schedule:
                cmd = scheduled(t)
                if not torch.equal(env.commands, cmd):  # a new entry, or a reset sampled its own command
                    env.commands = cmd.clone()
            snap = take_snapshot(env, 0, obs, policy, step=step, time=t)
            if logger is not None:
                logger.log_step(step, obs, snap)
            if renderer is not None:
                r0 = time.perf_counter()
                for frame in renderer.add(snap):
                    for w in writers:
                        w.add(frame)
                render_s += time.perf_counter() - r0
            obs, *_ = env.step(policy(obs))
    if logger is not None:
        logger.finish()
        # the layout again, its 3-D view now framing the whole walked path
        rec.send_blueprint(blueprint(has_gaze, has_depth, *framing(np.array(logger.path), heading)))
    for w in writers:
        w.close()
        print(f"wrote {os.path.abspath(w.path)} ({w.count} frames at {args.video_fps:g} fps, {w.backend})")
    if renderer is not None:
        renderer.close()
        print(f"rendering: {render_s:.1f} s for {renderer.frames_rendered} frames")
    env.close()
    if write_rrd:
        rec.disconnect()  # flushes and closes the file
        print(f"wrote {os.path.abspath(args.out)} ({args.steps} steps of env 0)")
    print(f"rollout: {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
