"""Gymnasium view of the insertion tasks: Dict observations, frame stacks, seeding.

``gym.make("embodied_envs/RJ45Insertion-v0")`` / ``"embodied_envs/SFPInsertion-v0"`` (after
``import embodied_envs``) build :class:`InsertionGymEnv` with ``task="rj45"`` / ``"sfp"``.

Observation (``obs_mode="pixels"``), time along the stack axis, oldest first:

* ``stereo``: uint8 ``(2, 8, 84, 84, 3)`` -- left/right wrist cameras, last 8 frames;
* ``ft``: float32 ``(6, 8)`` -- bias-compensated wrist force (N) and torque (N m);
* ``proprio``: float32 ``(7, 8)`` -- the 7 arm joint angles (rad);
* ``plan_action``: float32 ``(6,)`` -- the planner's action ``a_p`` for this step;
* ``contact_phase``: ``Discrete(2)`` -- 0 free space, 1 contact (from the planner).

``obs_mode="state"`` replaces ``stereo`` by ``pose``: float32 ``(6,)``, the tip position in the
receptacle frame (``l_y, l_z, l_x``, metres) and the part's rotation vector relative to the
receptacle (rad), and renders nothing. ``state_pose="exact"`` (default) gives the simulator's
truth; ``state_pose="estimate"`` gives what the planner knows instead: the tip from the TCP and
the grasp-offset estimate, in the frame of the receptacle-pose estimate (the same noisy
estimates the planner gets, drawn once per episode from ``pose_noise`` / ``grasp_noise``), so
that pose-noise robustness runs perturb the policy's input too.

Actions: float32 ``(6,)`` in [-1, 1], end-effector increments (see :mod:`.env`). Episodes
terminate on success or on a stop: the force reflex (``info["reflex"]``), a Panda joint limit or
simulation divergence (``info["sim_diverged"]``), see ``info["stop_reason"]``; they truncate at
``horizon`` steps (the env's own time limit; no TimeLimit wrapper is needed).
``info["is_success"]`` is full insertion without a stop.
"""

from __future__ import annotations

import inspect
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from embodied_envs.insertion.env import InsertionEnv  # noqa: E402
from embodied_envs.insertion.expert import InsertionExpert  # noqa: E402
from embodied_envs.insertion.geometry import TASKS  # noqa: E402
from embodied_envs.insertion.planner import InsertionPlanner  # noqa: E402

OBS_MODES = ("pixels", "state")
RENDER_MODES = ("rgb_array",)
SUCCESS_DETECTORS = ("geometric", "vision")
STATE_POSES = ("exact", "estimate")
FT_LIMIT = 1000.0  # N / N m; readings are clipped to the space
JOINT_LIMIT = 4.0  # rad, covers every Panda joint range
POSE_LIMIT = 4.0  # m / rad
_SIM_KWARGS = sorted(
    k for k in inspect.signature(InsertionEnv.__init__).parameters
    if k not in ("self", "robots", "task", "kwargs", "seed", "horizon"))


class InsertionGymEnv(gym.Env):
    """Gymnasium env for RJ45 / SFP insertion with a Franka Panda (robosuite + MuJoCo).

    Args:
        task: ``"rj45"`` or ``"sfp"``.
        obs_mode: ``"pixels"`` (stereo wrist cameras) or ``"state"`` (privileged pose).
        render_mode: ``None`` or ``"rgb_array"`` (the two wrist views side by side).
        frame_stack: number of stacked frames (8 in the paper).
        image_size: camera image height = width (84).
        success_detector: ``"geometric"`` (simulator truth) or ``"vision"`` (CNN on the
            stereo frames, weights shipped in ``insertion/weights``).
        vision_consecutive: with the vision detector, success needs this many positive frames
            in a row.
        state_pose: ``"exact"`` or ``"estimate"`` (state mode: what ``obs["pose"]`` is).
        horizon: time limit in policy steps.
        **kwargs: forwarded to :class:`~embodied_envs.insertion.env.InsertionEnv` (gains,
            randomisation ranges, pose noise, reward_config, ...); unknown names are errors.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(self, task: str = "rj45", obs_mode: str = "pixels", render_mode: str | None = None,
                 frame_stack: int = 8, image_size: int = 84, success_detector: str = "geometric",
                 vision_consecutive: int = 2, horizon: int = 200, state_pose: str = "exact",
                 **kwargs) -> None:
        if task not in TASKS:
            raise ValueError(f"task={task!r} is not valid; allowed values: {sorted(TASKS)}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode={obs_mode!r} is not valid; allowed values: {list(OBS_MODES)}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode={render_mode!r} is not valid; allowed values: {[None, *RENDER_MODES]}")
        if success_detector not in SUCCESS_DETECTORS:
            raise ValueError(f"success_detector={success_detector!r} is not valid; allowed "
                             f"values: {list(SUCCESS_DETECTORS)}")
        if state_pose not in STATE_POSES:
            raise ValueError(f"state_pose={state_pose!r} is not valid; allowed values: {list(STATE_POSES)}")
        if state_pose != "exact" and obs_mode != "state":  # a pixel observation has no pose to estimate
            raise ValueError(f"state_pose={state_pose!r} applies to obs_mode='state' only (obs_mode={obs_mode!r} "
                             "observes no pose); leave state_pose='exact' there")
        self.state_pose = state_pose
        if not isinstance(vision_consecutive, (int, np.integer)) or vision_consecutive < 1:
            raise ValueError(f"vision_consecutive={vision_consecutive!r} must be a positive integer")
        self.vision_consecutive = int(vision_consecutive)
        self._vision_streak = 0
        if not isinstance(frame_stack, (int, np.integer)) or frame_stack < 1:
            raise ValueError(f"frame_stack={frame_stack!r} must be a positive integer")
        if not isinstance(image_size, (int, np.integer)) or not 16 <= image_size <= 512:
            raise ValueError(f"image_size={image_size!r} must be an integer in [16, 512]")
        bad = sorted(set(kwargs) - set(_SIM_KWARGS))
        if bad:
            raise ValueError(f"unknown keyword argument(s) {bad} for InsertionGymEnv; allowed: "
                             f"task, obs_mode, render_mode, frame_stack, image_size, "
                             f"success_detector, vision_consecutive, horizon, state_pose, "
                             f"{', '.join(_SIM_KWARGS)}")
        self.task, self.obs_mode, self.render_mode = task, obs_mode, render_mode
        self.frame_stack, self.image_size = int(frame_stack), int(image_size)
        self.success_detector = success_detector
        self.sim = InsertionEnv(task=task, horizon=horizon, **kwargs)
        self.planner = InsertionPlanner(self.sim)
        self._renderer = None
        self._detector = None
        if success_detector == "vision":
            from embodied_envs.insertion.success import VisionSuccessDetector

            self._detector = VisionSuccessDetector.load_default(task)
        T, S = self.frame_stack, self.image_size
        obs = {
            "ft": spaces.Box(-FT_LIMIT, FT_LIMIT, (6, T), np.float32),
            "proprio": spaces.Box(-JOINT_LIMIT, JOINT_LIMIT, (7, T), np.float32),
            "plan_action": spaces.Box(-1.0, 1.0, (6,), np.float32),
            "contact_phase": spaces.Discrete(2),
        }
        if obs_mode == "pixels":
            obs = {"stereo": spaces.Box(0, 255, (2, T, S, S, 3), np.uint8), **obs}
        else:
            obs = {"pose": spaces.Box(-POSE_LIMIT, POSE_LIMIT, (6,), np.float32), **obs}
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._ft = np.zeros((6, T), np.float32)
        self._proprio = np.zeros((7, T), np.float32)
        self._stereo = np.zeros((2, T, S, S, 3), np.uint8) if obs_mode == "pixels" else None
        self._last_obs: dict | None = None
        self._plan = (np.zeros(6), 0)
        self._expert: InsertionExpert | None = None  # created by the first expert_action()
        self._expert_cache: tuple[dict | None, np.ndarray] = (None, np.zeros(6))

    # ------------------------------------------------------------------ helpers
    @property
    def renderer(self):
        """The stereo wrist-camera renderer (created on first use)."""
        if self._renderer is None:
            from embodied_envs.insertion.cameras import StereoRenderer

            self._renderer = StereoRenderer(self.sim, self.image_size, self.image_size)
        return self._renderer

    def _push(self, fill: bool = False) -> None:
        sim = self.sim
        ft = np.clip(sim.wrist_ft(), -FT_LIMIT, FT_LIMIT).astype(np.float32)
        q = sim._d.qpos[sim._arm_qpos].astype(np.float32)
        if fill:
            self._ft[:] = ft[:, None]
            self._proprio[:] = q[:, None]
        else:
            self._ft[:, :-1] = self._ft[:, 1:]
            self._ft[:, -1] = ft
            self._proprio[:, :-1] = self._proprio[:, 1:]
            self._proprio[:, -1] = q
        if self._stereo is not None:
            if fill:
                frame = self.renderer.render()
                self._stereo[:] = frame[:, None]
            else:
                self._stereo[:, :-1] = self._stereo[:, 1:]
                self.renderer.render(out=self._stereo[:, -1])

    def _pose(self) -> np.ndarray:
        return self.relative_pose(self.state_pose)

    def expert_action(self) -> np.ndarray:
        """The privileged expert's action ``(6,)`` for the current step (:mod:`.expert`).

        What the planner would execute with the exact receptacle pose and grasp offset, sliding the
        part off the rim instead of pressing it down. It reads the simulator's truth: a teacher
        for warm-up data and probes, not something a policy could observe. Repeated calls within
        one step return the same action (the expert advances once per step).
        """
        if self._last_obs is None:
            raise RuntimeError("expert_action() needs an episode: call reset() first")
        if self._expert_cache[0] is not self._last_obs:
            if self._expert is None:
                self._expert = InsertionExpert(self)
                self._expert.reset()
            self._expert_cache = (self._last_obs, self._expert.action())
        return self._expert_cache[1].copy()

    def relative_pose(self, source: str = "exact") -> np.ndarray:
        """The part tip's pose relative to the receptacle, float32 ``(6,)`` (state mode's ``pose``).

        ``l_y, l_z, l_x`` (m, receptacle frame) and the rotation vector of the part relative to the
        receptacle (rad). ``source="exact"``: the simulator's truth (the label a sim-trained pose
        estimator learns); ``"estimate"``: what the planner knows (TCP + grasp-offset estimate in
        the frame of the receptacle-pose estimate).
        """
        if source not in STATE_POSES:
            raise ValueError(f"source={source!r} is not valid; allowed values: {list(STATE_POSES)}")
        sim = self.sim
        d = sim._d
        if source == "exact":
            Rr = d.site_xmat[sim._seat_site].reshape(3, 3)
            Rp = d.site_xmat[sim._tip_site].reshape(3, 3)
            rel = Rr.T @ (d.site_xpos[sim._tip_site] - d.site_xpos[sim._seat_site])
        else:  # the planner's knowledge: TCP + grasp-offset estimate, estimated receptacle frame
            c, s_ = np.cos(sim.receptacle_yaw_estimate), np.sin(sim.receptacle_yaw_estimate)
            Rr = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
            Rp = d.site_xmat[sim._tcp_site].reshape(3, 3)
            tip = d.site_xpos[sim._tcp_site] + Rp @ sim.grasp_offset_estimate
            rel = Rr.T @ (tip - sim.receptacle_pos_estimate)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, (Rr.T @ Rp).flatten())
        rv = np.zeros(3)
        mujoco.mju_quat2Vel(rv, q, 1.0)
        pose = np.array([rel[0], rel[1], rel[2], *rv], np.float32)
        return np.clip(pose, -POSE_LIMIT, POSE_LIMIT)

    def _obs(self) -> dict:
        a_p, phase = self._plan
        obs = {
            "ft": self._ft.copy(),
            "proprio": self._proprio.copy(),
            "plan_action": a_p.astype(np.float32),
            "contact_phase": int(phase),
        }
        if self._stereo is not None:
            obs["stereo"] = self._stereo.copy()
        else:
            obs["pose"] = self._pose()
        return obs

    def _vision_success(self, st) -> bool:
        # classify the newest stereo pair (rendered for the detector in state mode); success
        # needs vision_consecutive positive frames in a row (debounce of one-frame early calls)
        frame = self._stereo[:, -1] if self._stereo is not None else self.renderer.render()
        self._vision_streak = self._vision_streak + 1 if self._detector.predict(frame) else 0
        return self._vision_streak >= self.vision_consecutive

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` reseeds every random draw of the env."""
        super().reset(seed=seed)
        self.sim.rng = np.random.default_rng(int(self.np_random.integers(2**63 - 1)))
        self.sim.reset()
        self.planner.reset()
        if self._expert is not None:
            self._expert.reset()
        self._vision_streak = 0
        self._plan = self.planner.act()
        self._push(fill=True)
        obs = self._obs()
        self._last_obs = obs
        return obs, {"success": False, "is_success": False, "sim_diverged": False, "reflex": False,
                     "stop_reason": None, "plan_phase": self.planner.phase}

    def step(self, action):
        """One 50 ms control period."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        success_fn = None
        pushed = [False]
        if self._detector is not None:
            def success_fn(st):
                if self._stereo is not None:
                    self._push()
                    pushed[0] = True
                return self._vision_success(st)
        reward, done, info = self.sim.step_physics(a, success_fn=success_fn)
        diverged = bool(info["sim_diverged"])
        if diverged:
            obs = {k: np.copy(v) if isinstance(v, np.ndarray) else v
                   for k, v in self._last_obs.items()}  # the last finite observation
            terminated, truncated = True, False
        else:
            if not pushed[0]:
                self._push()
            self._plan = self.planner.act()
            obs = self._obs()
            # a stop (force reflex, joint limit) ends the episode as a failure, not a time-out
            terminated = bool(info["success"]) or info.get("stop_reason") is not None
            truncated = bool(done and not terminated)
        self._last_obs = obs
        info["is_success"] = bool(info["success"])
        info["plan_phase"] = self.planner.phase
        return obs, float(reward), terminated, truncated, info

    def render(self):
        """``rgb_array``: the newest left and right wrist frames side by side."""
        if self.render_mode is None:
            return None
        if self._stereo is not None:
            left, right = self._stereo[0, -1], self._stereo[1, -1]
        else:
            left, right = self.renderer.render()
        return np.concatenate([left, right], axis=1)

    def close(self):
        """Free the renderer and the simulation."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.sim is not None and self.sim.sim is not None:
            self.sim.close()
