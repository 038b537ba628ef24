"""train.py end to end on a tiny run: checkpoints, their metadata, atomic writes, variant checks."""

from __future__ import annotations

import math
import os

import pytest
import torch

import train
from taga.runner import CheckpointMismatchError


def load_script(name: str):
    """The module of scripts/<name>.py (the scripts are not a package)."""
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("run"))
    train.main(["--task", "g1_taga", "--num_envs", "2", "--max_iterations", "1", "--terrain", "flat",
                "--log_dir", d, "--device", "cpu"])
    return d


def test_checkpoint_is_written_atomically_with_metadata(run_dir):
    files = os.listdir(run_dir)
    pts = [f for f in files if f.endswith(".pt")]
    assert "model_0.pt" in pts
    assert not [f for f in files if f.startswith(".tmp_")]  # no half-written file left behind
    ckpt = torch.load(os.path.join(run_dir, "model_0.pt"), weights_only=True)
    assert ckpt["infos"]["meta"] == {"task": "g1_taga", "variant": "taga", "stage": 1, "settings": []}
    for key in ("actor_state_dict", "critic_state_dict", "cmoe_state_dict", "discriminator_state_dict"):
        assert key in ckpt


def test_resume_and_variant_mismatch(run_dir):
    ckpt = os.path.join(run_dir, "model_0.pt")
    with pytest.raises(CheckpointMismatchError, match="variant"):
        train.main(["--task", "g1_taga", "--fullscan", "--num_envs", "2", "--max_iterations", "1", "--terrain", "flat",
                    "--checkpoint", ckpt, "--log_dir", run_dir + "_fs"])


def test_stage2_needs_a_checkpoint(run_dir):
    with pytest.raises(SystemExit, match="checkpoint"):
        train.main(["--task", "g1_taga", "--stage", "2", "--num_envs", "2", "--max_iterations", "1"])


def test_conflicting_ablation_flags_are_rejected():
    with pytest.raises(SystemExit):
        train.main(["--task", "g1_taga", "--fullscan", "--hs-only", "--max_iterations", "1"])


def test_stage2_fine_tunes_from_stage1(run_dir, tmp_path):
    ckpt = os.path.join(run_dir, "model_0.pt")
    out = str(tmp_path / "stage2")
    train.main(["--task", "g1_taga", "--stage", "2", "--num_envs", "2", "--max_iterations", "1", "--terrain", "flat",
                "--checkpoint", ckpt, "--log_dir", out])
    s2 = torch.load(os.path.join(out, "model_0.pt"), weights_only=True)
    assert s2["infos"]["meta"]["stage"] == 2


def test_play_writes_a_rerun_recording(run_dir, tmp_path):
    import play

    out = str(tmp_path / "play.rrd")
    play.main(["--checkpoint", os.path.join(run_dir, "model_0.pt"), "--num_envs", "1", "--steps", "3",
               "--terrain", "flat", "--out", out])
    assert os.path.getsize(out) > 1000


def test_export_matches_pytorch(run_dir, tmp_path, capsys):
    import export

    export.main(["--checkpoint", os.path.join(run_dir, "model_0.pt"), "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert os.path.exists(tmp_path / "policy.onnx") and os.path.exists(tmp_path / "policy.pt")
    onnx_err = float(text.split("max |onnx - torch| = ")[1].split(",")[0])
    assert onnx_err < 1e-5


def test_evaluation_counts_successes_and_failures(run_dir):
    from evaluate import load_policy
    from taga.evaluation import EvalCfg, evaluate, wilson_interval

    factory, policy = load_policy(os.path.join(run_dir, "model_0.pt"))
    res = evaluate(factory, policy, EvalCfg(trials=2, sets=("gaps",), time_limit_s=0.1))
    low, high = wilson_interval(0, 2)
    assert res == [{"terrain": "gaps", "trials": 2, "successes": 0, "success_rate": 0.0, "ci95_low": low,
                    "ci95_high": high, "difficulty": "table1"}]  # 0.1 s cannot reach the goal line
    assert low == 0.0 and 0.6 < high < 0.7  # two failures leave a wide interval


def test_evaluation_settings_reach_the_evaluation_env(run_dir):
    from evaluate import load_policy

    ckpt = os.path.join(run_dir, "model_0.pt")
    factory, _ = load_policy(ckpt, settings=["env.commands.lane_gain=1.0", "env.terminations.stall_window_s=3.0"])
    task = factory()
    assert task.env.commands.lane_gain == 1.0 and task.env.terminations.stall_window_s == 3.0
    assert task.env.observations.noise is False  # still the clean conditions
    assert load_policy(ckpt)[0]().env.commands.lane_gain is None
    with pytest.raises(SystemExit, match="--set env.commands.no_such_field"):
        load_policy(ckpt, settings=["env.commands.no_such_field=1"])


def test_checkpoint_onto_another_terrain_keeps_the_learner_not_the_episodes(run_dir, tmp_path):
    """--checkpoint with --terrain: the policy, optimisers and iteration count carry over (the run continues at
    iteration 1); the env's curriculum and episodes of the flat run (a 4 x 4 grid of flat tiles) cannot fit a 3 x 6
    terrain grid (a full load raises on the grid's shape), and are left out."""
    d = str(tmp_path / "grid")
    train.main(["--task", "g1_taga", "--num_envs", "2", "--max_iterations", "1", "--terrain", "grid",
                "--set", "env.terrain.num_rows=3", "--set", "env.terrain.num_cols=6",
                "--checkpoint", os.path.join(run_dir, "model_0.pt"), "--log_dir", d, "--device", "cpu"])
    assert "model_1.pt" in os.listdir(d)
    a = torch.load(os.path.join(run_dir, "model_0.pt"), weights_only=True)
    b = torch.load(os.path.join(d, "model_1.pt"), weights_only=True)
    assert b["iter"] == a["iter"] + 1


def test_level_probe_pins_a_level_and_reports_each_type(run_dir):
    level_probe = load_script("level_probe")
    rows = level_probe.probe(os.path.join(run_dir, "model_0.pt"), level=1, num_envs=4, command_vx=0.5, seconds=0.2)
    assert sum(r["envs"] for r in rows) == 4
    assert all(r["level"] == 1 for r in rows)  # pinned on row 1, not the curriculum's start levels
    assert len({r["type"] for r in rows}) == len(rows)
    for r in rows:
        assert r["lasted"] == 1.0  # 0.2 s: every first episode ends by its time-out
        assert 0.0 <= r["walked_min"] <= r["walked_mean"] <= r["walked_max"] < 0.5
        assert r["illegal_contact"] == 0.0 and r["low_height"] == 0.0
        assert r["dwell_s"] == 0.0  # none came within half a metre of the course (walked < 0.5 m)
        assert math.isnan(r["pad_pace"]) and math.isnan(r["course_pace"])  # no env reached the course
        assert 0.0 <= r["retreat_m"] < 0.5
        assert 0.0 < r["lateral_m"] < 0.2  # the spawn point is on the centre line; 0.2 s moves the pelvis a little
        # the heading error over the episode's steps: the spawn yaw's noise, little turned in 0.2 s
        assert abs(r["heading_mean"]) <= r["heading_rms"] + 1e-6 and 0.0 < r["heading_rms"] < 0.5
    # --types: the envs go round the columns of those types (the grid's three gaps columns, then its beam)
    pinned = level_probe.probe(os.path.join(run_dir, "model_0.pt"), level=2, num_envs=4, command_vx=0.5, seconds=0.1,
                               types=("beams", "gaps"))
    assert {(r["type"], r["envs"], r["level"]) for r in pinned} == {("gaps", 3, 2), ("beams", 1, 2)}


def test_level_probe_paces_are_distance_over_time_of_the_envs_that_reached_the_course():
    paces = load_script("level_probe").paces
    walked, farthest = torch.tensor([3.0, 0.5, 0.8, 2.0]), torch.tensor([3.0, 0.5, 1.5, 2.0])
    dwell, on_course = torch.tensor([1.0, 2.0, 0.5, 2.5]), torch.tensor([4.0, 0.0, 1.0, 2.0])
    pad, course = paces(walked, farthest, dwell, on_course, edge=1.0)
    # env 1 never reached the edge; env 2 went 0.5 m beyond it and came back 0.2 m behind it
    assert pad == pytest.approx((0.5 / 1.0 + 0.5 / 0.5 + 0.5 / 2.5) / 3)
    assert course == pytest.approx((2.0 / 4.0 - 0.2 / 1.0 + 1.0 / 2.0) / 3)
    assert all(math.isnan(v) for v in paces(walked[1:2], farthest[1:2], dwell[1:2], on_course[1:2], edge=1.0))


def test_foothold_support_is_the_share_of_the_sole_over_ground():
    fp = load_script("foothold_probe")
    import numpy as np

    edge = lambda x, y: np.where(np.asarray(x) < 1.0, 0.0, -1.5)  # ground up to x = 1 m, a trench beyond
    sites = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.2, 0.0, 0.0], [0.5, 0.0, 0.2]])
    yaw = np.array([0.0, 0.0, np.pi / 2, 0.0, 0.0])
    got = fp.sole_support(sites, yaw, edge)
    # 9 points heel to toe (4 of them before the edge), 3 across: across the edge 4/9; turned 90 degrees the sole
    # lies along the edge, its left row at x = 1 - 0.0275 on ground: 1/3; past the edge 0; a sole 0.2 m above
    # flat ground (a swing foot) has no ground within reach: 0
    assert got == pytest.approx([1.0, 4 / 9, 1 / 3, 0.0, 0.0])
    lane = np.arange(-1.0, 8.0, 0.025)
    profile = np.where((lane >= 1.0 - 1e-9) & (lane < 1.25 - 1e-9), -1.5, 0.0)
    near, far = fp.first_trench(lane, profile, 0.0)
    assert far - near == pytest.approx(0.25) and near == pytest.approx(1.0, abs=0.0125)
    assert fp.first_trench(lane, np.zeros_like(lane), 0.0) is None


def test_foothold_probe_reads_the_trench_of_the_level(run_dir):
    fp = load_script("foothold_probe")
    rows = fp.probe(os.path.join(run_dir, "model_0.pt"), level=2, num_envs=3, command_vx=0.5, seconds=0.6, types=("gaps",))
    assert [r["type"] for r in rows] == ["gaps"] and rows[0]["envs"] == 3
    r = rows[0]
    # row 2 is the first pit row's successor: difficulty 1/8 of the 0.10-1.30 m ramp, a 0.25 m trench
    assert r["gap_width_m"] == pytest.approx(0.25, abs=0.03)
    assert r["attempts"] == 0  # 0.6 s from the spawn point: nobody reached the trench 1 m ahead
    assert r["touchdowns"] == 0 or 0.0 <= r["support_mean"] <= 1.0


def test_gait_probe_reports_a_consistent_contact_pattern(run_dir):
    gait_probe = load_script("gait_probe")
    r = gait_probe.probe(os.path.join(run_dir, "model_0.pt"), num_envs=2, command_vx=0.5, seconds=0.6, warmup_s=0.2)
    assert r["envs_kept"] == 2  # 0.6 s from the default pose: nobody has fallen yet
    assert r["double_support"] + r["single_support"] + r["flight"] == pytest.approx(1.0)
    assert -0.01 <= r["swing_height_median"] <= r["swing_height_p90"] <= r["swing_height_max"] < 0.5
    assert abs(r["vx"]) < 1.0 and r["touchdowns_per_s"] >= 0.0 and 0.0 <= r["swing_airborne"] <= 1.0
    assert (r["swing_s"] > 0.0) == (r["touchdowns_per_s"] > 0.0)
    assert (r["swing_s_median"] > 0.0) == (r["swing_s"] > 0.0) and 0.0 <= r["taps"] <= 1.0
    if r["touchdowns_per_s"] > 0.0:
        assert r["step_length"] == pytest.approx(r["vx"] / r["touchdowns_per_s"])
    with pytest.raises(ValueError, match="warmup_s"):
        gait_probe.probe(os.path.join(run_dir, "model_0.pt"), seconds=0.5, warmup_s=0.5)


def test_ship_checkpoint_records_the_lineage_it_is_given(run_dir, tmp_path):
    ship = load_script("ship_checkpoint")
    out = str(tmp_path / "shipped.pt")
    ship.main([os.path.join(run_dir, "model_0.pt"), out, "--command", "python train.py --task g1_taga",
               "--num_envs", "2", "--samples", "12345", "--wall_clock_s", "60.5", "--record", "max_level=2"])
    ckpt = torch.load(out, weights_only=True)
    t = ckpt["infos"]["training"]
    assert t["iterations"] == 1 and t["samples"] == 12345 and t["wall_clock_s"] == 60.5 and t["max_level"] == "2"
    assert ckpt["infos"]["meta"]["task"] == "g1_taga" and "actor_state_dict" in ckpt  # still a train.py file
    ship.main([os.path.join(run_dir, "model_0.pt"), out, "--command", "c", "--num_envs", "2"])
    assert torch.load(out, weights_only=True)["infos"]["training"]["samples"] == 1 * 2 * 24
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        ship.main([os.path.join(run_dir, "model_0.pt"), out, "--command", "c", "--num_envs", "2", "--record", "x"])


def test_curriculum_curve_reads_the_logged_per_type_levels(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    cc = load_script("curriculum_curve")
    w = SummaryWriter(str(tmp_path))
    for it in range(4):
        w.add_scalar("Curriculum/terrain_level", 0.5 * it, it)
        w.add_scalar("Curriculum/level_gaps", float(it), it)
        w.add_scalar("Curriculum/level_1_fraction", 0.25, it)  # a level share, not a type
        w.add_scalar("Perf/collection_time", 1.0, it)
        w.add_scalar("Perf/learning_time", 8.0, it)
    w.close()
    rows = cc.load_scalars([str(tmp_path)])
    assert [rows[i]["type:gaps"] for i in range(4)] == [0.0, 1.0, 2.0, 3.0]
    assert not any(k.startswith("type:") and k != "type:gaps" for r in rows.values() for k in r)
    assert rows[3]["wall_h"] == pytest.approx(4 * 9.0 / 3600)
    assert cc.running_mean([1.0, 2.0, 3.0, 4.0], 2) == pytest.approx([1.0, 1.5, 2.5, 3.5])


def test_curriculum_curve_counts_levels_by_the_recorded_column_types(tmp_path):
    import terrains

    cc = load_script("curriculum_curve")
    default = terrains.allocate_columns(terrains.DEFAULT_PROPORTIONS, 20)
    assert default[12] == "boxes"
    cols, levels = torch.tensor([11, 12, 12, 0]), torch.tensor([1, 2, 4, 3])
    legacy = {"levels": levels, "cols": cols, "grid": [10, 20]}  # saved before the column types were recorded
    retyped = {**legacy, "column_types": default[:12] + ["beams"] + default[13:]}
    torch.save({"env_state": {"curriculum": legacy}}, tmp_path / "model_5.pt")
    torch.save({"env_state": {"curriculum": retyped}}, tmp_path / "model_9.pt")
    got = cc.per_type_levels([str(tmp_path)])
    assert got[5] == {"beams": (1.0, 1), "boxes": (3.0, 4), "stairs_up": (3.0, 3)}
    assert got[9] == {"beams": (7 / 3, 4), "stairs_up": (3.0, 3)}
    # weighted by the default shares of the types present: beams 0.05, boxes 0.15, stairs up 0.05
    assert cc.share_weighted_level(got[5]) == pytest.approx((0.05 * 1 + 0.15 * 3 + 0.05 * 3) / 0.25)
    assert math.isnan(cc.share_weighted_level({}))


def test_plot_training_reads_the_gait_logs_into_csv_and_png(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    pt = load_script("plot_training")
    run = tmp_path / "run"
    w = SummaryWriter(str(run))
    for it in range(3):
        w.add_scalar("Train/mean_episode_length", 100.0 + it, it)
        w.add_scalar("Curriculum/terrain_level", 0.5 * it, it)
        w.add_scalar("Gait/touchdowns_per_s", 7.0 - it, it)
        w.add_scalar("Gait/swing_s", 0.1 * (it + 1), it)
    w.close()
    rows = pt.load_run(str(run))
    assert [r["touchdowns_per_s"] for r in rows] == [7.0, 6.0, 5.0]
    assert [r["swing_s"] for r in rows] == pytest.approx([0.1, 0.2, 0.3])
    assert "track_lin_vel" not in rows[0]  # a tag the run did not log stays out
    pt.write_csv(rows, str(tmp_path / "c.csv"))
    header, first = open(tmp_path / "c.csv").read().splitlines()[:2]
    assert "swing_s" in header.split(",") and first.split(",")[header.split(",").index("touchdowns_per_s")] == "7.0"
    pt.plot({"run": rows}, str(tmp_path / "c.png"), {"run": 10})
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_kl_share_splits_the_adam_step_over_every_actor_parameter(run_dir):
    ks = load_script("kl_share")
    mu, std = torch.zeros(3, 29), torch.ones(3, 29)
    assert ks.gaussian_kl(mu, std, mu, std) == 0.0
    assert ks.gaussian_kl(mu, std, mu + 1.0, std) == pytest.approx(0.5 * 29)  # (mu0 - mu1)^2 / 2 per dimension
    assert ks.gaussian_kl(mu, std, mu + 1e-5, std) == pytest.approx(0.5e-10 * 29, rel=1e-3)  # an optimiser step's size
    assert ks.gaussian_kl(mu, std, mu, 2 * std) == pytest.approx(29 * (torch.log(torch.tensor(2.0)).item() + 1 / 8 - 0.5))
    assert ks.group_of("net.decoder.experts.3.0.weight") == "net.decoder.experts"
    assert ks.group_of("net.proprio_encoder.0.bias") == "net.proprio_encoder"
    assert ks.group_of("distribution.std_param") == "distribution"
    r = ks.kl_shares(os.path.join(run_dir, "model_0.pt"), num_envs=2, steps=4)
    sd = torch.load(os.path.join(run_dir, "model_0.pt"), weights_only=True)["actor_state_dict"]
    buffers = ("obs_normalizer.", "net.point_features.point_offset", "net.point_features.point_scale",
               "net.point_features.point_centre_mask")
    trained = sum(v.numel() for k, v in sd.items() if not k.startswith(buffers))
    assert sum(g["params"] for g in r["groups"].values()) == trained  # every trainable parameter in one group
    assert r["total_kl"] > 0.0 and all(g["kl"] > 0.0 for g in r["groups"].values())  # every group's step moves it
    assert {"distribution", "net.proprio_encoder", "net.decoder.experts"} <= set(r["groups"])
    assert set(r["inputs"]) == {"proprio", "gait", "height_scan", "depth"} and all(v >= 0.0 for v in r["inputs"].values())
    assert r["inputs"]["proprio"] > 0.0  # two envs' proprio histories differ, and the action reads them
    assert set(r["critic"]) == {"privileged", "proprio", "gait", "height_scan"}  # the value's inputs, the scan by role
    assert r["critic"]["privileged"] > 0.0 and all(v >= 0.0 for v in r["critic"].values())
    assert [g["target"] for g in r["gaze"]] == [None, *ks.GAZE_TARGETS]
    assert r["gaze"][0]["action_kl"] == 0.0  # the gaze as trained: the policy itself
    xs = [g["roi_x_m"] for g in r["gaze"][1:]]
    assert xs == sorted(xs) and -0.7 <= xs[0] and xs[-1] <= 1.3  # moved forward, inside the scan


def test_renormalise_points_keeps_the_policy_and_its_resume_sidecar(run_dir, tmp_path):
    from evaluate import load_policy
    from taga.envs.g1_env import G1TagaEnv
    from taga.runner import resume_sidecar

    rp = load_script("renormalise_points")
    src = os.path.join(run_dir, "model_0.pt")
    out = str(tmp_path / "renorm" / "model_0.pt")
    rp.main([src, out, "--z_reference", "0.0", "--z_scale", "1.0"])  # back to raw points
    ckpt = torch.load(out, weights_only=True)
    sd = ckpt["actor_state_dict"]
    assert sd["net.point_features.point_offset"].tolist() == [0.0, 0.0, 0.0]
    assert sd["net.point_features.point_scale"].tolist() == [1.0, 1.0, 1.0]
    src_ckpt = torch.load(src, weights_only=True)
    assert not torch.equal(sd["net.point_features.coord_mlp.0.weight"], src_ckpt["actor_state_dict"]["net.point_features.coord_mlp.0.weight"])
    if "resume_file" in src_ckpt:
        assert os.path.isfile(resume_sidecar(out)) and ckpt["resume_file"]["token"] == src_ckpt["resume_file"]["token"]
    factory, before = load_policy(src)
    _, after = load_policy(out)
    env = G1TagaEnv(factory().env, num_envs=2, seed=0)
    try:
        obs = env.get_observations()
        with torch.inference_mode():
            torch.testing.assert_close(after(obs), before(obs), atol=1e-4, rtol=1e-4)  # the same policy
    finally:
        env.close()
    with pytest.raises(SystemExit, match="another file"):
        rp.main([src, src])
    # --xy switches the crop's x, y (and only that buffer moves): this one changes the policy
    flipped = str(tmp_path / "flip" / "model_0.pt")
    was = bool(src_ckpt["actor_state_dict"]["net.point_features.point_centre_mask"][0] > 0.5)
    rp.main([src, flipped, "--xy", "absolute" if was else "relative"])
    fsd = torch.load(flipped, weights_only=True)["actor_state_dict"]
    assert fsd["net.point_features.point_centre_mask"].tolist() == ([0.0, 0.0, 0.0] if was else [1.0, 1.0, 0.0])
    ssd = src_ckpt["actor_state_dict"]
    for n in ssd:  # the same z normalisation again: equal up to the float32 round trip of the stored scale
        if n != "net.point_features.point_centre_mask":
            torch.testing.assert_close(fsd[n], ssd[n], atol=1e-6, rtol=1e-6)


def test_move_gaze_shifts_the_mean_gaze_and_nothing_else(run_dir, tmp_path):
    mg = load_script("move_gaze")
    src = os.path.join(run_dir, "model_0.pt")
    before = float(mg.mean_gaze(src, num_envs=2, steps=3)[0])
    out = str(tmp_path / "moved" / "model_0.pt")
    mg.main([src, out, "--r_x", "0.7", "--num_envs", "2", "--steps", "3"])
    after = float(mg.mean_gaze(out, num_envs=2, steps=3)[0])
    assert abs(after - 0.7) < 0.05 and abs(before - 0.7) > 0.1  # the gaze moved there (the steps differ a little)
    a, b = (torch.load(p, weights_only=True)["actor_state_dict"] for p in (src, out))
    changed = [k for k in a if not torch.equal(a[k], b[k])]
    assert len(changed) == 1 and changed[0].startswith("net.f_roi.") and changed[0].endswith(".bias")
    assert torch.equal(a[changed[0]][1], b[changed[0]][1])  # r_y's entry untouched
    with pytest.raises(SystemExit, match="r_x"):
        mg.main([src, out, "--r_x", "1.5"])


def test_set_action_std_changes_the_noise_and_nothing_else(run_dir, tmp_path):
    from evaluate import load_policy
    from taga.runner import resume_sidecar

    sa = load_script("set_action_std")
    src = os.path.join(run_dir, "model_0.pt")
    out = str(tmp_path / "std" / "model_0.pt")
    sa.main([src, out, "--std", "0.3"])
    a, b = (torch.load(p, weights_only=True) for p in (src, out))
    sd_a, sd_b = a["actor_state_dict"], b["actor_state_dict"]
    assert [k for k in sd_a if not torch.equal(sd_a[k], sd_b[k])] == ["distribution.std_param"]
    assert sd_b["distribution.std_param"].tolist() == pytest.approx([0.3] * 29)
    assert not torch.allclose(sd_a["distribution.std_param"], sd_b["distribution.std_param"])
    if "resume_file" in a:
        assert os.path.isfile(resume_sidecar(out))
    assert a["iter"] == b["iter"]
    assert all(torch.equal(v, b["critic_state_dict"][k]) for k, v in a["critic_state_dict"].items())
    with pytest.raises(ValueError, match="positive"):
        sa.set_std(sd_a, 0.0)
    with pytest.raises(SystemExit, match="another file"):
        sa.main([src, src, "--std", "0.3"])


def test_distill_teacher_fits_the_student_to_the_teacher_and_keeps_the_rest(run_dir, tmp_path):
    from _compare import same

    dt = load_script("distill_teacher")
    src = os.path.join(run_dir, "model_0.pt")
    out = str(tmp_path / "distilled" / "model_0.pt")
    teacher = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints", "g1_mlp_stage2.pt")
    rows = dt.distill(src, teacher, out, iterations=2, num_envs=2, settings=("env.terrain.kind='flat'",), buffer=2,
                      epochs=30, mini_batch=48, lr=1e-3, beta_iterations=1, log=lambda *_: None)
    assert [r["beta"] for r in rows] == [1.0, 0.0]
    # the student's error against the teacher's labels falls when fitted on them (the first rollout is the
    # teacher's own walk); that it carries over to new states is the real run's figure (docs/results.md 2m)
    assert all(r["mse_after_fit"] < 0.2 * r["mse_on_new_states"] for r in rows)
    a, b = (torch.load(p, weights_only=True) for p in (src, out))
    assert a["iter"] == b["iter"] and a["iterations_done"] == b["iterations_done"]
    for key in ("actor_state_dict", "critic_state_dict"):
        assert any(not torch.equal(v, b[key][k]) for k, v in a[key].items() if v.is_floating_point())
    for key in ("discriminator_state_dict", "disc_optimizer_state_dict", "cmoe_state_dict", "optimizer_state_dict"):
        same(a[key], b[key], key)
    # the actor's observation normaliser is the PPO run's, not refitted on the DAgger data
    norm = [k for k in a["actor_state_dict"] if "normalizer" in k]
    assert norm and all(torch.equal(a["actor_state_dict"][k], b["actor_state_dict"][k]) for k in norm)
    # g1_taga augments with the mirror, so the distillation fits the mirrored samples too by default
    assert b["infos"]["meta"]["distilled_from"] == {"teacher": "g1_mlp_stage2.pt", "iterations": 2, "mirror": True}
    with pytest.raises(SystemExit, match="another file"):
        dt.distill(src, teacher, src, iterations=1)


def test_distill_teacher_with_the_mirror_fits_the_symmetrised_teacher(run_dir, tmp_path):
    """The blind baseline's teacher was trained without the mirror and is asymmetric; fitted on it alone the student
    inherits that asymmetry, fitted on the mirrored samples as well it comes out near symmetric."""
    from evaluate import load_policy

    dt = load_script("distill_teacher")
    src = os.path.join(run_dir, "model_0.pt")
    teacher = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints", "g1_mlp_stage2.pt")
    kw = dict(iterations=1, num_envs=4, settings=("env.terrain.kind='flat'",), buffer=1, epochs=40, mini_batch=48,
              lr=1e-3, beta_iterations=1, log=lambda *_: None)
    off = dt.distill(src, teacher, str(tmp_path / "off" / "model_0.pt"), mirror=False, **kw)[-1]
    on = dt.distill(src, teacher, str(tmp_path / "on" / "model_0.pt"), mirror=True, **kw)[-1]
    # the teacher's own asymmetry on states of the same kind (the student's flat-ground env, teacher driving)
    from taga.envs.g1_env import G1TagaEnv
    from taga.tasks import apply_setting, task_for_checkpoint

    _, t_policy = load_policy(teacher)
    task = task_for_checkpoint(torch.load(src, weights_only=True))
    apply_setting(task, "env.terrain.kind='flat'")
    env = G1TagaEnv(task.env, num_envs=4, seed=0)
    obs, rows = env.get_observations(), []
    with torch.no_grad():
        for _ in range(24):
            rows.append(obs.clone())
            obs, *_ = env.step(t_policy(obs))
    t_asym = dt.asymmetry(t_policy, torch.cat(rows))
    assert t_asym > 0.1  # the premise: the teacher is far from symmetric
    assert off["asymmetry"] > 0.5 * t_asym
    assert on["asymmetry"] < 0.25 * off["asymmetry"]


def test_distill_teacher_refuses_a_teacher_whose_actions_mean_something_else():
    from tensordict import TensorDict

    from taga.tasks import get_task

    dt = load_script("distill_teacher")
    student = get_task("g1_taga").env
    obs = TensorDict({"proprio": torch.zeros(1, 3), "gait": torch.zeros(1, 4)}, batch_size=[1])
    dt.check_compatible(get_task("g1_mlp").env, student, ["proprio", "gait"], obs)  # the recipe's: same actions
    with pytest.raises(ValueError, match="action_scale_by_effort"):
        dt.check_compatible(get_task("g1_mlp", paper=True).env, student, ["proprio"], obs)
    with pytest.raises(ValueError, match="'depth'"):
        dt.check_compatible(get_task("g1_mlp").env, student, ["proprio", "depth"], obs)


def test_widen_mlp_starts_the_seeing_teacher_from_the_blind_walk(tmp_path):
    from tensordict import TensorDict

    from taga.tasks import get_task

    wm = load_script("widen_mlp")
    blind = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "checkpoints", "g1_mlp_stage2.pt")
    out = str(tmp_path / "widened" / "model_0.pt")
    wm.main(["--blind", blind, "--out", out, "--num_envs", "2", "--steps", "3", "--set", "env.terrain.kind='flat'"])
    ckpt = torch.load(out, weights_only=True)
    assert ckpt["infos"]["meta"]["task"] == "g1_mlp_scan" and ckpt["infos"]["meta"]["variant"] == "mlp_scan"
    b = torch.load(blind, weights_only=True)["actor_state_dict"]["mlp.0.weight"]
    w = ckpt["actor_state_dict"]["mlp.0.weight"]
    assert torch.equal(w[:, : b.shape[1]], b) and w.shape[1] == b.shape[1] + 3 * 21 * 21
    assert ckpt["learning_rate"] == torch.load(blind, weights_only=True)["learning_rate"]  # not the initial 1e-3
    d = str(tmp_path / "run")
    train.main(["--task", "g1_mlp_scan", "--checkpoint", out, "--num_envs", "2", "--max_iterations", "1",
                "--terrain", "flat", "--log_dir", d, "--device", "cpu"])
    assert torch.load(os.path.join(d, "model_0.pt"), weights_only=True)["iterations_done"] == 1
    # its actions mean what the TAGA student's do, and the student's env hands out every group it reads
    dt = load_script("distill_teacher")
    teacher = get_task("g1_mlp_scan")
    obs = TensorDict({g: torch.zeros(1, 3) for g in ("proprio", "gait", "height_scan")}, batch_size=[1])
    dt.check_compatible(teacher.env, get_task("g1_taga").env, teacher.train["obs_groups"]["actor"], obs)
    with pytest.raises(SystemExit, match="g1_mlp"):
        wm.main(["--blind", out, "--out", str(tmp_path / "again.pt")])


def test_lane_probe_reports_each_envs_first_episode(run_dir):
    lp = load_script("lane_probe")
    r = lp.lane_probe(os.path.join(run_dir, "model_0.pt"), envs=3, steps=5)
    assert set(r) == {"ended", "heading_error", "mean_abs_heading_error", "lateral", "progress"}
    assert all(v.shape == (3,) for v in r.values())
    assert bool((r["heading_error"].abs() <= torch.pi).all())


def test_a_checkpoints_policy_interface_settings_follow_it_and_its_training_settings_do_not(tmp_path):
    import argparse

    from taga.tasks import apply_setting, get_task, task_for_checkpoint

    recorded = ["env.gait_period_from_reference=True", "env.gait_period_max_s=0.95", "reward.alive=9.0",
                "env.terminations.stall_window_s=3.0", "env.action_clip=5.0"]
    ckpt = {"infos": {"meta": {"task": "g1_mlp", "stage": 1, "settings": recorded}}}
    task, plain = task_for_checkpoint(ckpt), get_task("g1_mlp")
    assert task.env.gait_period_from_reference and task.env.gait_period_max_s == 0.95 and task.env.action_clip == 5.0
    # what the policy was trained for is not carried: the reward weights and terminations stay the task's
    assert task.env.reward_weights == plain.env.reward_weights
    assert task.env.terminations.stall_window_s == plain.env.terminations.stall_window_s != 3.0
    # a continued run inherits what its own --sets leave alone; a --set of the same key wins
    path = str(tmp_path / "model_0.pt")
    torch.save(ckpt, path)
    args = argparse.Namespace(settings=["env.gait_period_max_s=1.0"])
    task = get_task("g1_mlp")
    apply_setting(task, args.settings[0])  # as train.build applies the run's --sets
    train.inherit_interface_settings(args, task, path)
    assert task.env.gait_period_from_reference and task.env.gait_period_max_s == 1.0 and task.env.action_clip == 5.0
    assert args.settings == ["env.gait_period_from_reference=True", "env.action_clip=5.0", "env.gait_period_max_s=1.0"]
    assert task.env.reward_weights == plain.env.reward_weights
