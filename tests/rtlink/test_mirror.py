"""The control PC's robot model: the torque it computes from the measured arm joints."""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from embodied_algos.rtlink.client import mirror_for_control
from embodied_envs.insertion.gym_env import InsertionGymEnv


def test_the_mirror_gives_the_in_process_torque():
    env = InsertionGymEnv(task="rj45", obs_mode="state")
    try:
        obs, _ = env.reset(seed=10001)
        for _ in range(30):  # into contact, the compliant grasp deflected
            obs, *_ = env.step(obs["plan_action"])
        sim = env.sim
        m, d, ctrl = sim._m, sim._d, sim.controller
        mirror = copy.copy(d)  # the control PC's copy: arm joints measured, the rest at rest
        mirror.qpos[:] = 0.0
        mirror.qvel[:] = 0.0
        ref = copy.copy(d)
        mine = copy.deepcopy(ctrl, memo={id(m): m, id(d): mirror})
        theirs = copy.deepcopy(ctrl, memo={id(m): m, id(d): ref})
        mujoco.mj_step1(m, ref)
        theirs.apply(0.5)  # the robot's own controller on the full state
        tau_full = theirs.tau.copy()
        mirror.qpos[:] = d.qpos  # (only for the exactness check below)
        mirror.qvel[:] = d.qvel
        both = copy.deepcopy(ctrl, memo={id(m): m, id(d): mirror})
        mirror_for_control(m, mirror, sim._arm_qpos, sim._arm_dof, d.qpos[sim._arm_qpos], d.qvel[sim._arm_dof])
        both.apply(0.5)
        assert np.allclose(both.tau, tau_full, rtol=0, atol=1e-9)  # the partial forward pass is enough
        # the control PC measures the arm joints only: fingers and grasp spring at rest in its model
        mirror.qpos[:] = 0.0
        mirror.qvel[:] = 0.0
        mirror.qpos[sim._finger_qpos] = d.qpos[sim._finger_qpos]  # the gripper's width is known
        mirror.qpos[sim._arm_qpos] = 0.0
        mirror_for_control(m, mirror, sim._arm_qpos, sim._arm_dof, d.qpos[sim._arm_qpos], d.qvel[sim._arm_dof])
        mine.apply(0.5)
        err = np.abs(mine.tau - tau_full)
        assert err.max() < 0.05, err  # N m, against 1-30 N m of holding torque
        assert np.abs(tau_full).max() > 1.0
    finally:
        env.close()
