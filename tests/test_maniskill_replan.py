"""The re-planning insertion experts, PlugCharger and PegInsertionSide (gea_envs/domains/maniskill.py
REPLAN): state-only, no rendering.

The expert before it tracked a plan made once at reset; a little action noise then put the grasp off
the plan and the planned insertion missed the receptacle. These tests run the state-only simulator
(~2 s an episode); the first ManiSkill sim of a process takes a few seconds more.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("mani_skill", reason="needs the maniskill extra")
pytest.importorskip("mplib", reason="needs the maniskill extra")

from vulkan import skip_without_vulkan  # noqa: E402

import gea_envs  # noqa: E402
from gea_envs.domains import maniskill as ms  # noqa: E402

TEST = gea_envs.benchmark_config("maniskill").splits["test"]
# A test-split seed (offset into the split) whose reset plan succeeds without noise (192 steps) but
# not under i.i.d. Gaussian noise of std NOISE on the arm actions (generator seed 0), where the
# re-planning expert still plugs the charger in (175 steps); found among offsets 0-11, on which the
# re-planning expert succeeded 10 times under this noise and the reset plan's tracker 6.
SEED, NOISE = 4, 0.005


@pytest.fixture(scope="module")
def sims():
    """A state-only pd_joint_delta_pos PlugCharger sim and a pd_joint_pos planning copy."""
    with skip_without_vulkan():
        live = ms.make_maniskill_sim("PlugCharger-v1", "state", control_mode="pd_joint_delta_pos")
        planning = ms._ActionRecorder(ms.make_maniskill_sim("PlugCharger-v1", "state"))
    yield live, planning
    live.close()
    planning.env.close()


def reset_plan(planning, sim_seed: int) -> list[np.ndarray]:
    """The expert before re-planning: ManiSkill's solution run once on the planning copy."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ms.load_solution("solvePlugCharger")(planning, seed=sim_seed, debug=False, vis=False)
    return planning.actions


def run(sim, sim_seed: int, target_at, noise: float, steps: int = 200) -> int | None:
    """Track ``target_at(step)`` as MotionPlanningExpert does (plus noise); the success step or None."""
    rng = np.random.default_rng(0)
    for step in range(steps):
        target = target_at(step)
        qpos = sim.agent.robot.get_qpos()[0, :7].cpu().numpy().astype(np.float64)
        arm = np.clip((target[:7] - qpos) / ms.arm_step_size(sim) + rng.standard_normal(7) * noise, -1, 1)
        _, _, _, _, info = sim.step(np.append(arm, target[7]).astype(np.float32))
        if bool(info["success"]):
            return step + 1
    return None


def test_replanning_expert_plugs_in_under_noise_where_the_reset_plan_fails(sims):
    live, planning = sims
    sim_seed = TEST.start + SEED
    plan = reset_plan(planning, sim_seed)
    live.reset(seed=sim_seed)
    assert run(live, sim_seed, lambda t: plan[min(t, len(plan) - 1)], 0.0) is not None  # the plan itself works
    live.reset(seed=sim_seed)
    assert run(live, sim_seed, lambda t: plan[min(t, len(plan) - 1)], NOISE) is None
    live.reset(seed=sim_seed)
    tracker = ms.ReplanningTracker(live, ms.REPLAN["PlugCharger"])
    assert run(live, sim_seed, tracker.target, NOISE) is not None
    assert tracker.failure is None


# A PegInsertionSide test-split sim seed (the leaderboard's and the closed loop's episode 1, run seed 0)
# whose reset plan fails within 200 steps even without noise; the re-planning expert inserts the peg in 110 steps.
PEG_SIM_SEED = 1665587603


def test_replanning_peg_expert_inserts_where_the_reset_plan_fails():
    with skip_without_vulkan():
        live = ms.make_maniskill_sim("PegInsertionSide-v1", "state", control_mode="pd_joint_delta_pos")
        planning = ms._ActionRecorder(ms.make_maniskill_sim("PegInsertionSide-v1", "state"))
    try:
        assert TEST.start <= PEG_SIM_SEED < TEST.stop
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ms.load_solution("solvePegInsertionSide")(planning, seed=PEG_SIM_SEED, debug=False, vis=False)
        plan = planning.actions
        live.reset(seed=PEG_SIM_SEED)
        assert run(live, PEG_SIM_SEED, lambda t: plan[min(t, len(plan) - 1)], 0.0) is None
        live.reset(seed=PEG_SIM_SEED)
        tracker = ms.ReplanningTracker(live, ms.REPLAN["PegInsertionSide"])
        assert run(live, PEG_SIM_SEED, tracker.target, 0.0) is not None
        assert tracker.failure is None
    finally:
        live.close()
        planning.env.close()


def test_a_planned_move_ends_at_the_pose_it_was_asked_for(sims):
    # mplib's screw path alone ends millimetres off a long move (see LivePlanner.move); the
    # planner's path, bent onto the pose's inverse kinematics, ends on it.
    import sapien

    live, _ = sims
    live.reset(seed=TEST.start + SEED)
    plan = ms.LivePlanner.on(live, 0.5, 0.1)
    tcp = ms.pose_of(live.agent.tcp)
    goal = sapien.Pose(tcp.p + np.array([0.05, 0.2, 0.1]), tcp.q)
    qpos = live.agent.robot.get_qpos().cpu().numpy()[0]
    raw = plan.solver.planner.plan_screw(np.concatenate([goal.p, goal.q]), qpos, qpos_step=0.1,
                                         time_step=live.control_timestep)
    targets = list(plan.move(goal))
    assert np.allclose(targets[-1][:7], plan.last) and targets[-1][7] == ms.GRIPPER_OPEN
    reached = plan.commanded()
    assert ms.pose_gap(reached, goal)[0] < 1e-5
    plan.last = np.asarray(raw["position"][-1], dtype=np.float64)
    assert ms.pose_gap(plan.commanded(), goal)[0] > 1e-3  # what the correction is for


def test_tracker_holds_its_last_target_after_the_program_ends(sims):
    live, _ = sims

    def two_targets(sim, plan):
        yield np.arange(8, dtype=np.float32)
        yield np.ones(8, dtype=np.float32)

    live.reset(seed=TEST.start)
    tracker = ms.ReplanningTracker(live, ms.Replan(two_targets, 0.5))
    assert tracker.target(0)[0] == 0.0
    assert np.array_equal(tracker.target(5), np.ones(8)) and len(tracker.targets) == 2
