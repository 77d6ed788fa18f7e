"""The vision route that trains on a CPU: a frozen, pretrained stereo encoder in the env.

The paper's pixel configuration trains a DrQ encoder through the critic on 2 x 8 x 84 x 84 stacks,
re-encoding every stack of the batch five times per update: 0.14 training steps/s on this CPU.
Here the expensive part is moved out of the SAC update. A small stereo encoder, pretrained once
(:mod:`embodied_algos.residual_sac.pretrain_vision`) and frozen, runs **inside the env**, once per
rendered frame, and the observation carries its compact feature vector instead of the images:

* ``vision_features``: float32 ``(D,)``, the encoder's features of the newest stereo frame(s);
* ``ft`` (6, 8), ``proprio`` (7, 8), ``plan_action`` (6,), ``contact_phase``: as in pixel mode.

Nothing privileged is observed (no ``pose``); the replay buffer stores ``D`` floats a step instead
of images, and an SAC update costs what a state-mode update costs.

Two encoder designs share one file format (``design`` in the file's meta):

* ``"pose"`` (:class:`StereoPoseEncoder`, the shipped one): a convolutional tower shared by both
  cameras, spatial-softmax keypoints per camera, an MLP to a ``latent_dim`` bottleneck and a
  linear head trained (supervised, on the simulator's ground truth) to regress the relative
  plug-to-receptacle pose, as a sim-trained pose estimator would be. Features: the pose estimate
  (6: ``l_y, l_z, l_x`` in m and a rotation vector in rad, the units of state mode's ``pose``)
  followed by the bottleneck (``latent_dim``, tanh);
* ``"autoencoder"`` (:class:`StereoAutoencoder`): a convolutional autoencoder that reconstructs
  both 42 x 42 views through a ``latent_dim`` tanh bottleneck (SAC-AE style); features: the
  bottleneck.

Usage::

    import gymnasium as gym, embodied_envs
    env = gym.make("embodied_envs/RJ45InsertionVision-v0")         # shipped weights "rj45"
    env = gym.make("embodied_envs/RJ45InsertionVision-v0", vision_weights="my_encoder.pt")
    from embodied_algos.residual_sac.vision import load_vision_encoder
    encoder = load_vision_encoder("rj45")                             # the module itself
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

from embodied_algos.residual_sac.extractors import (
    POSE_DIMS,
    VISION_FEATURES_KEY,
    shipped_weights_file,
)
from embodied_envs.insertion.gym_env import POSE_LIMIT, InsertionGymEnv

__all__ = ["DESIGNS", "FEATURES_KEY", "InsertionVisionEnv", "SpatialSoftmax", "StereoAutoencoder",
           "StereoPoseEncoder", "load_vision_encoder", "save_vision_encoder", "shipped_vision_weights"]

#: the observation key that carries the encoder's features
FEATURES_KEY = VISION_FEATURES_KEY
#: per-camera frame layout the encoders read: (cameras, frames, H, W, RGB)
N_CAMERAS = 2


def shipped_vision_weights(task: str) -> Path:
    """Path of the stereo encoder weights shipped for ``task`` (``"rj45"`` / ``"sfp"``)."""
    return shipped_weights_file(task, "_vision.pt", "vision encoder")


def _to_camera_batch(stereo: torch.Tensor) -> tuple[torch.Tensor, int]:
    """``(B, cams, k, H, W, 3)`` 0..255 -> ``(B * cams, k * 3, H, W)`` in [-0.5, 0.5], and B."""
    b, cams, k, h, w, c = stereo.shape
    x = stereo.float().permute(0, 1, 2, 5, 3, 4).reshape(b * cams, k * c, h, w)
    return x / 255.0 - 0.5, b


class SpatialSoftmax(nn.Module):
    """Per channel, the softmax-weighted mean image position: ``(N, C, H, W)`` -> ``(N, 2C)``.

    The output holds the expected row coordinates of every channel, then the expected column
    coordinates, both in [-1, 1] (a keypoint per channel, with sub-pixel resolution).
    """

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """Keypoints ``(N, 2C)`` of feature maps ``(N, C, H, W)``."""
        n, c, hh, ww = h.shape
        p = F.softmax(h.flatten(2), dim=-1).view(n, c, hh, ww)
        rows = torch.linspace(-1.0, 1.0, hh, device=h.device, dtype=h.dtype)
        cols = torch.linspace(-1.0, 1.0, ww, device=h.device, dtype=h.dtype)
        return torch.cat([(p.sum(3) * rows).sum(2), (p.sum(2) * cols).sum(2)], dim=1)


def _conv_tower(in_ch: int, filters: int, strides: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    ch = in_ch
    for i, s in enumerate(strides):
        layers.append(nn.Conv2d(ch, filters, 3, stride=s))
        if i < len(strides) - 1:
            layers.append(nn.ReLU())
        ch = filters
    return nn.Sequential(*layers)


class StereoPoseEncoder(nn.Module):
    """Stereo pose regressor whose pose estimate and bottleneck are the policy's vision features.

    ``(B, 2, k, H, W, 3)`` pixels 0..255 -> per camera (shared weights): ``/255 - 0.5``,
    Conv(32, 3x3, stride 2), Conv(32, stride 2), 2 x Conv(32, stride 1) (ReLU between) ->
    spatial-softmax keypoints (64 per camera) -> concat (128) -> Linear(256), ReLU ->
    Linear(``latent_dim``), LayerNorm, tanh (the bottleneck) -> Linear(6): the normalised pose.

    Normalised pose (:meth:`normalise`, what the loss compares): the rotation vector standardised
    with the ``pose_mean`` / ``pose_std`` buffers (set by the pretraining), the position
    ``asinh(p / position_scale)``: about linear within ``position_scale`` of the receptacle axis and
    seat, logarithmic beyond, so that a millimetre near the mouth weighs as much as centimetres far
    away (where the receptacle may be out of view and the pose cannot be seen).

    Args:
        in_shape: the stack the encoder reads, ``(cameras, frames, H, W, 3)``, e.g. ``(2, 1, 84, 84, 3)``.
        filters: conv channels.
        hidden: MLP width.
        latent_dim: bottleneck size (appended to the pose estimate in the features; 0 = pose only).
        position_scale: metres; ``None`` standardises the position like the rotation.
    """

    design = "pose"

    def __init__(self, in_shape: Sequence[int] = (N_CAMERAS, 1, 84, 84, 3), filters: int = 32,
                 hidden: int = 256, latent_dim: int = 16, position_scale: float | None = 0.005) -> None:
        super().__init__()
        self.in_shape = _check_in_shape(in_shape)
        cams, k = self.in_shape[0], self.in_shape[1]
        self.filters, self.hidden, self.latent_dim = int(filters), int(hidden), int(latent_dim)
        if position_scale is not None and not float(position_scale) > 0:
            raise ValueError(f"position_scale={position_scale!r} must be > 0 (metres) or None")
        self.position_scale = None if position_scale is None else float(position_scale)
        self.tower = _conv_tower(3 * k, self.filters, (2, 2, 1, 1))
        self.keypoints = SpatialSoftmax()
        self.mlp = nn.Sequential(nn.Linear(cams * 2 * self.filters, self.hidden), nn.ReLU())
        width = self.latent_dim if self.latent_dim > 0 else self.hidden
        self.bottleneck = (nn.Sequential(nn.Linear(self.hidden, self.latent_dim), nn.LayerNorm(self.latent_dim),
                                         nn.Tanh()) if self.latent_dim > 0 else nn.Identity())
        self.pose_head = nn.Linear(width, POSE_DIMS)
        self.register_buffer("pose_mean", torch.zeros(POSE_DIMS))
        self.register_buffer("pose_std", torch.ones(POSE_DIMS))
        self.features_dim = POSE_DIMS + self.latent_dim

    def config(self) -> dict[str, Any]:
        """Constructor arguments (stored in the weights file)."""
        return {"in_shape": list(self.in_shape), "filters": self.filters, "hidden": self.hidden,
                "latent_dim": self.latent_dim, "position_scale": self.position_scale}

    def set_normalisation(self, pose: np.ndarray | torch.Tensor) -> None:
        """Set ``pose_mean`` / ``pose_std`` from training labels ``(M, 6)`` (the position's mean
        stays 0 and its std ``position_scale`` when that is set)."""
        pose = torch.as_tensor(pose, dtype=torch.float32)
        mean, std = pose.mean(0), pose.std(0, unbiased=False).clamp_min(1e-6)
        if self.position_scale is not None:
            mean[:3], std[:3] = 0.0, self.position_scale
        self.pose_mean.copy_(mean)
        self.pose_std.copy_(std)

    def normalise(self, pose: torch.Tensor) -> torch.Tensor:
        """Poses ``(B, 6)`` (m, rad) -> the normalised units the head predicts."""
        z = (pose - self.pose_mean) / self.pose_std
        return torch.cat([torch.asinh(z[:, :3]), z[:, 3:]], 1) if self.position_scale is not None else z

    def denormalise(self, z: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalise`."""
        if self.position_scale is not None:
            z = torch.cat([torch.sinh(z[:, :3]), z[:, 3:]], 1)
        return z * self.pose_std + self.pose_mean

    def _latent(self, stereo: torch.Tensor) -> torch.Tensor:
        x, b = _to_camera_batch(stereo)
        kp = self.keypoints(self.tower(x)).reshape(b, -1)
        return self.bottleneck(self.mlp(kp))

    def normalised_pose(self, stereo: torch.Tensor) -> torch.Tensor:
        """The head's output: the pose in normalised units (what the loss sees)."""
        return self.pose_head(self._latent(stereo))

    def predict_pose(self, stereo: torch.Tensor) -> torch.Tensor:
        """Pose estimate ``(B, 6)``: tip position in the receptacle frame (m), rotation vector (rad)."""
        return self.denormalise(self.normalised_pose(stereo))

    def forward(self, stereo: torch.Tensor) -> torch.Tensor:
        """Features ``(B, 6 + latent_dim)``: the pose estimate, then the bottleneck."""
        z = self._latent(stereo)
        pose = self.denormalise(self.pose_head(z))
        return torch.cat([pose, z], dim=1) if self.latent_dim > 0 else pose


class StereoAutoencoder(nn.Module):
    """Convolutional stereo autoencoder (the measured alternative to :class:`StereoPoseEncoder`).

    Encoder, per camera (shared weights): Conv(32, 3x3, stride 2), Conv(32, s2), Conv(32, s1),
    Conv(32, s2) (ReLU between) -> flatten both cameras -> Linear(``latent_dim``), LayerNorm, tanh.
    Decoder: Linear -> per camera (32, 8, 8) -> ConvTranspose x 3 -> Conv(3): both views at half
    resolution (42 x 42 for 84 x 84 input), compared with the 2 x 2 average-pooled input.

    Args:
        in_shape: ``(cameras, frames, H, W, 3)``.
        filters: conv channels.
        latent_dim: bottleneck size (the features).
    """

    design = "autoencoder"

    def __init__(self, in_shape: Sequence[int] = (N_CAMERAS, 1, 84, 84, 3), filters: int = 32,
                 latent_dim: int = 32) -> None:
        super().__init__()
        self.in_shape = _check_in_shape(in_shape)
        cams, k, h, w, _ = self.in_shape
        if latent_dim < 1:
            raise ValueError(f"latent_dim={latent_dim!r} must be >= 1 for the autoencoder")
        self.filters, self.latent_dim = int(filters), int(latent_dim)
        self.tower = nn.Sequential(_conv_tower(3 * k, self.filters, (2, 2, 1, 2)), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            self._grid = self.tower[0](torch.zeros(1, 3 * k, h, w)).shape[-2:]
        n_flat = cams * self.filters * self._grid[0] * self._grid[1]
        self.head = nn.Sequential(nn.Linear(n_flat, self.latent_dim), nn.LayerNorm(self.latent_dim), nn.Tanh())
        self.decoder_in = nn.Linear(self.latent_dim, n_flat)
        f = self.filters
        self.decoder = nn.Sequential(
            nn.ReLU(), nn.ConvTranspose2d(f, f, 3, stride=2), nn.ReLU(),
            nn.ConvTranspose2d(f, f, 3, stride=1), nn.ReLU(),
            nn.ConvTranspose2d(f, f, 3, stride=2, output_padding=1), nn.ReLU(),
            nn.Conv2d(f, 3 * k, 3, padding=1))
        self.target_shape = (h // 2, w // 2)
        self.features_dim = self.latent_dim

    def config(self) -> dict[str, Any]:
        """Constructor arguments (stored in the weights file)."""
        return {"in_shape": list(self.in_shape), "filters": self.filters, "latent_dim": self.latent_dim}

    def forward(self, stereo: torch.Tensor) -> torch.Tensor:
        """Features ``(B, latent_dim)``."""
        x, b = _to_camera_batch(stereo)
        return self.head(self.tower(x).reshape(b, -1))

    def reconstruct(self, z: torch.Tensor) -> torch.Tensor:
        """Latents ``(B, latent_dim)`` -> half-resolution views ``(B * cams, 3k, H/2, W/2)``."""
        b = z.shape[0]
        h = self.decoder_in(z).reshape(b * self.in_shape[0], self.filters, *self._grid)
        out = self.decoder(h)
        return F.interpolate(out, size=self.target_shape, mode="bilinear", align_corners=False) \
            if tuple(out.shape[-2:]) != self.target_shape else out

    def loss(self, stereo: torch.Tensor) -> torch.Tensor:
        """Reconstruction MSE against the 2 x 2 average-pooled input (pixel units / 255)."""
        x, _ = _to_camera_batch(stereo)
        target = F.adaptive_avg_pool2d(x, self.target_shape)
        return F.mse_loss(self.reconstruct(self(stereo)), target)


DESIGNS: dict[str, type[nn.Module]] = {"pose": StereoPoseEncoder, "autoencoder": StereoAutoencoder}


def _check_in_shape(in_shape: Sequence[int]) -> tuple[int, ...]:
    shape = tuple(int(s) for s in in_shape)
    if len(shape) != 5 or shape[0] != N_CAMERAS or shape[1] < 1 or shape[-1] != 3 or min(shape[2:4]) < 32:
        raise ValueError(f"in_shape must be ({N_CAMERAS}, frames >= 1, H >= 32, W >= 32, 3), got {tuple(in_shape)}")
    return shape


def save_vision_encoder(encoder: nn.Module, path: str | Path, meta: Mapping[str, Any] | None = None,
                        half: bool = True) -> Path:
    """Write ``encoder`` (either design) to ``path``: ``{"design", "config", "state_dict", "meta"}``.

    Args:
        encoder: a :class:`StereoPoseEncoder` or :class:`StereoAutoencoder`.
        path: output file (parent folders are created).
        meta: how the weights were made (also written by the pretraining as ``<path>.json``).
        half: store the floating-point tensors as float16 (half the size; loading casts them back
            to float32; the pose error this costs is measured in the pretraining's metrics).
    """
    path = Path(path)
    state = {k: (v.half() if half and v.is_floating_point() else v).clone()
             for k, v in encoder.state_dict().items()}
    if isinstance(encoder, StereoAutoencoder):  # the decoder is not needed to produce features
        state = {k: v for k, v in state.items() if not k.startswith(("decoder", "decoder_in"))}
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"design": encoder.design, "config": encoder.config(), "state_dict": state,
                "meta": dict(meta or {})}, path)
    return path


def _resolve(weights: str | Path) -> Path:
    if isinstance(weights, str) and weights in ("rj45", "sfp"):
        return shipped_vision_weights(weights)
    return Path(weights)


def load_vision_encoder(weights: str | Path, stereo_shape: Sequence[int] | None = None) -> nn.Module:
    """Build the encoder a weights file describes, load it and put it in eval mode, frozen.

    Args:
        weights: a file written by :func:`save_vision_encoder` (the pretraining), or ``"rj45"`` /
            ``"sfp"`` for the shipped weights.
        stereo_shape: the env's stereo stack ``(cameras, frames, H, W, 3)``; when given, the
            encoder must be able to read it: the same cameras and image size, and at least as
            many frames as the encoder takes (it reads the newest ones).

    Returns:
        The encoder (``features_dim``, ``in_shape``, ``design`` and the file's ``meta`` attached
        as ``.meta``), with ``requires_grad`` off.

    Raises:
        ValueError: naming the file: it does not exist or is not a vision weights file, its
            design is unknown, its tensors do not fit the architecture it describes (the
            mismatched names and shapes are listed), or it expects other stereo stacks than
            ``stereo_shape`` (both shapes are given).
    """
    path = _resolve(weights)
    if not path.is_file():
        raise ValueError(f"vision encoder weights file {str(path)!r} does not exist (give a file written by "
                         f"'embodied pretrain-encoders --vision', or 'rj45' / 'sfp' for the shipped ones)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise ValueError(f"{str(path)!r} is not a readable vision encoder weights file: {exc}") from exc
    need = ("design", "config", "state_dict")
    if not isinstance(blob, dict) or any(k not in blob for k in need):
        keys = sorted(blob) if isinstance(blob, dict) else type(blob).__name__
        raise ValueError(f"{str(path)!r} is not a vision encoder weights file: it must hold the keys "
                         f"{list(need)} (+ 'meta'); found {keys}")
    design = blob["design"]
    if design not in DESIGNS:
        raise ValueError(f"{str(path)!r}: unknown design {design!r}; allowed: {sorted(DESIGNS)}")
    config = dict(blob["config"])
    try:
        encoder = DESIGNS[design](**config)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{str(path)!r}: its config {config} does not describe a {design!r} encoder: {exc}") from exc
    own = {k: v for k, v in encoder.state_dict().items()
           if not (design == "autoencoder" and k.startswith(("decoder", "decoder_in")))}
    state = blob["state_dict"]
    missing, unexpected = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    wrong = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(v.shape)}"
             for k, v in own.items() if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or unexpected or wrong:
        raise ValueError(f"{str(path)!r}: the tensors do not match the {design!r} encoder of config {config}: "
                         f"missing {missing}, unexpected {unexpected}, shapes {wrong}")
    if stereo_shape is not None:
        env_shape = tuple(int(s) for s in stereo_shape)
        want = encoder.in_shape
        if len(env_shape) != 5 or env_shape[0] != want[0] or env_shape[2:] != want[2:] or env_shape[1] < want[1]:
            raise ValueError(
                f"{str(path)!r} expects stereo stacks of shape {want} (cameras, frames, H, W, RGB; it reads the "
                f"newest {want[1]} frame(s)), but the env gives {env_shape}: use image_size={want[2]} and "
                f"frame_stack >= {want[1]}, or weights trained for these frames")
    encoder.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()},
                            strict=False)
    encoder.eval()
    encoder.requires_grad_(False)
    encoder.meta = dict(blob.get("meta", {}))
    encoder.weights_path = str(path)
    return encoder


class InsertionVisionEnv(InsertionGymEnv):
    """Insertion env whose observation holds the frozen stereo encoder's features, not the images.

    The cameras render every step as in pixel mode (``stereo`` is kept internally, for the
    encoder, ``render()`` and the vision success detector); the encoder reads the newest stereo
    frame(s) once per step and the observation has ``vision_features`` (float32 ``(D,)``) in
    place of ``stereo``. ``ft``, ``proprio``, ``plan_action`` and ``contact_phase`` are pixel
    mode's. Registered as ``embodied_envs/RJ45InsertionVision-v0`` / ``SFPInsertionVision-v0``.

    Args:
        task: ``"rj45"`` or ``"sfp"``.
        vision_weights: ``"default"`` (the weights shipped for ``task``), ``"rj45"`` / ``"sfp"``,
            or a file written by ``embodied pretrain-encoders --vision``.
        **kwargs: every :class:`~embodied_envs.insertion.gym_env.InsertionGymEnv` argument except
            ``obs_mode`` (always the cameras).

    Raises:
        ValueError: ``obs_mode`` other than ``"pixels"``, or weights that are missing, broken, or
            made for other stereo stacks than ``frame_stack`` / ``image_size`` give (the message
            names the file and both shapes).
    """

    def __init__(self, task: str = "rj45", vision_weights: str | Path = "default", **kwargs: Any) -> None:
        mode = kwargs.pop("obs_mode", "pixels")
        if mode != "pixels":
            raise ValueError(f"obs_mode={mode!r} is not valid for InsertionVisionEnv: it always renders the "
                             f"cameras and observes their features (allowed: 'pixels'); the privileged-pose "
                             f"variant is obs_mode='state' of InsertionGymEnv (embodied_envs/*InsertionState-v0)")
        super().__init__(task=task, obs_mode="pixels", **kwargs)
        weights = task if isinstance(vision_weights, str) and vision_weights == "default" else vision_weights
        self.vision_encoder = load_vision_encoder(weights, self.observation_space["stereo"].shape)
        self.vision_weights = self.vision_encoder.weights_path
        self._n_frames = self.vision_encoder.in_shape[1]
        dim = int(self.vision_encoder.features_dim)
        obs = {FEATURES_KEY: spaces.Box(-POSE_LIMIT, POSE_LIMIT, (dim,), np.float32)}
        obs.update((k, v) for k, v in self.observation_space.spaces.items() if k != "stereo")
        self.observation_space = spaces.Dict(obs)

    @torch.no_grad()
    def encode_newest(self) -> np.ndarray:
        """The encoder's features ``(D,)`` of the newest stereo frame(s) (float32, clipped to the space)."""
        frames = torch.from_numpy(np.ascontiguousarray(self._stereo[None, :, -self._n_frames:]))
        feats = self.vision_encoder(frames)[0].numpy()
        return np.clip(feats, -POSE_LIMIT, POSE_LIMIT).astype(np.float32)

    def _obs(self) -> dict:
        a_p, phase = self._plan
        return {
            FEATURES_KEY: self.encode_newest(),
            "ft": self._ft.copy(),
            "proprio": self._proprio.copy(),
            "plan_action": a_p.astype(np.float32),
            "contact_phase": int(phase),
        }
