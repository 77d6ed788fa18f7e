"""Multimodal feature extractor for residual SAC: stereo vision, force/torque, proprioception.

Three parallel streams (the paper's table), concatenated:

* ``stereo`` (2 cameras x 8 frames x 84 x 84 x RGB) -> :class:`VisionEncoder` (DrQ 4-layer CNN,
  Linear, LayerNorm, tanh) -> 50 features, with :class:`RandomShift` augmentation in training;
* ``ft`` (6 x 8) -> 4-layer :class:`CausalConvEncoder` -> 12 features;
* ``proprio`` (7 x 8) -> 5-layer :class:`CausalConvEncoder` -> 12 features.

The two causal encoders can be pre-trained as autoencoders (:class:`CausalConvAutoencoder`,
:mod:`embodied_algos.residual_sac.pretrain`) and loaded with ``encoder_weights=``. Any other
observation key (``pose``, ``plan_action``, the one-hot ``contact_phase``) is appended flattened.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

STREAM_KEYS = ("stereo", "ft", "proprio")
FT_LAYERS, PROPRIO_LAYERS = 4, 5
#: the two streams whose encoders can be pre-trained (and loaded with ``encoder_weights=``)
MODALITIES = ("ft", "proprio")
#: default input scale of the force/torque encoder before pretraining: 20 N, 2 N m
FT_DEFAULT_STD = (20.0, 20.0, 20.0, 2.0, 2.0, 2.0)
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: state mode's privileged relative pose; the vision route's features (their first POSE_DIMS
#: values are the "pose" encoder design's estimate of it, in the same units)
POSE_KEY, VISION_FEATURES_KEY = "pose", "vision_features"
#: the pose's layout: 3 positions (m), then a 3-value rotation vector (rad)
POSE_DIMS = 6


def shipped_weights_file(task: str, suffix: str = "_encoders.pt", what: str = "encoder") -> Path:
    """Path of the ``<task><suffix>`` weights shipped with the package; a ValueError naming the
    tasks that have them otherwise."""
    path = WEIGHTS_DIR / f"{task}{suffix}"
    if not path.is_file():
        allowed = sorted(p.name.removesuffix(suffix) for p in WEIGHTS_DIR.glob(f"*{suffix}"))
        raise ValueError(f"no shipped {what} weights for task={task!r}; available: {allowed}")
    return path


def shipped_weights(task: str) -> Path:
    """Path of the encoder weights shipped with the package for ``task`` (``"rj45"``/``"sfp"``)."""
    return shipped_weights_file(task)


class RandomShift(nn.Module):
    """DrQ-style random shift: replicate-pad by ``pad`` pixels, crop back at a random offset.

    Each sample of the batch gets its own integer offset in ``[0, 2 * pad]`` along each axis;
    all channels of a sample (every camera and frame) move together. Identity in eval mode.

    Args:
        pad: padding in pixels (4 for 84 x 84 images, as in DrQ).
    """

    def __init__(self, pad: int = 4) -> None:
        super().__init__()
        if pad < 0:
            raise ValueError(f"pad={pad!r} must be >= 0")
        self.pad = int(pad)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Shift ``x`` of shape ``(B, C, H, W)``; returns the same shape."""
        if not self.training or self.pad == 0:
            return x
        b, _, h, w = x.shape
        padded = F.pad(x, (self.pad,) * 4, mode="replicate")
        off = torch.randint(0, 2 * self.pad + 1, (b, 2), device=x.device)
        rows = off[:, 0, None] + torch.arange(h, device=x.device)  # (B, H)
        cols = off[:, 1, None] + torch.arange(w, device=x.device)  # (B, W)
        batch = torch.arange(b, device=x.device)[:, None, None]
        # advanced indexing moves the indexed dims first: (B, H, W, C)
        crop = padded.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]
        return crop.permute(0, 3, 1, 2)


def stack_stereo(stereo: torch.Tensor) -> torch.Tensor:
    """``(B, cams, frames, H, W, 3)`` -> ``(B, cams * frames * 3, H, W)`` (channels: cam, frame, rgb)."""
    b, n_cam, n_frame, h, w, c = stereo.shape
    return stereo.permute(0, 1, 2, 5, 3, 4).reshape(b, n_cam * n_frame * c, h, w)


class VisionEncoder(nn.Module):
    """DrQ encoder for the stacked stereo frames.

    ``(B, cams, frames, H, W, 3)`` pixels in 0..255 -> ``/255 - 0.5`` -> (random shift in
    training) -> Conv(32, 3x3, stride 2) -> 3 x Conv(32, 3x3, stride 1), ReLU after each ->
    flatten -> Linear -> LayerNorm -> tanh -> ``features_dim``.

    Args:
        in_shape: ``(cams, frames, H, W, 3)``, e.g. ``(2, 8, 84, 84, 3)``.
        features_dim: output features (50).
        n_filters: filters per conv layer (32).
        augment: apply :class:`RandomShift` in training mode.
        pad: the shift's padding.
    """

    def __init__(self, in_shape: Sequence[int], features_dim: int = 50, n_filters: int = 32,
                 augment: bool = True, pad: int = 4) -> None:
        super().__init__()
        if len(in_shape) != 5 or in_shape[-1] != 3:
            raise ValueError(f"stereo shape must be (cams, frames, H, W, 3), got {tuple(in_shape)}")
        n_cam, n_frame, h, w, c = (int(s) for s in in_shape)
        in_ch = n_cam * n_frame * c
        self.shift = RandomShift(pad) if augment else nn.Identity()
        self.convs = nn.Sequential(
            nn.Conv2d(in_ch, n_filters, 3, stride=2), nn.ReLU(),
            nn.Conv2d(n_filters, n_filters, 3, stride=1), nn.ReLU(),
            nn.Conv2d(n_filters, n_filters, 3, stride=1), nn.ReLU(),
            nn.Conv2d(n_filters, n_filters, 3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.convs(torch.zeros(1, in_ch, h, w)).shape[1]
        self.head = nn.Sequential(nn.Linear(n_flat, features_dim), nn.LayerNorm(features_dim),
                                  nn.Tanh())
        self.features_dim = int(features_dim)

    def forward(self, stereo: torch.Tensor) -> torch.Tensor:
        """Pixels (float or uint8, 0..255) ``(B, cams, frames, H, W, 3)`` -> ``(B, features_dim)``."""
        x = stack_stereo(stereo.float()) / 255.0 - 0.5
        return self.head(self.convs(self.shift(x)))


class CausalConv1d(nn.Conv1d):
    """1-D convolution padded on the left only: output at ``t`` sees inputs ``<= t``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int,
                 dilation: int = 1) -> None:
        super().__init__(in_channels, out_channels, kernel_size, dilation=dilation)
        self.left_pad = (kernel_size - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C_in, T)`` -> ``(B, C_out, T)``."""
        return super().forward(F.pad(x, (self.left_pad, 0)))


class CausalConvEncoder(nn.Module):
    """Causal temporal ConvNet for a ``(C, T)`` sensor window (time last, oldest first).

    ``(x - mean) / std`` per channel (buffers, clipped to ``+-clip``) -> ``n_layers`` causal
    Conv1d (kernel 3, dilations 1, 2, 4, 4, ..., ``hidden`` channels, GELU) -> per-time-step
    Linear -> tanh. :meth:`step_features` returns the features at every time step; ``forward``
    the last one, which sees the whole window (receptive field 23 steps for 4 layers, 31 for
    5, >= the 8-step window).

    Args:
        in_channels: sensor channels ``C`` (6 for force/torque, 7 for joint angles).
        n_layers: causal conv layers (4 for force/torque, 5 for proprioception).
        features_dim: output features (12).
        hidden: channels of every conv layer.
        kernel_size: temporal kernel size.
        mean, std: initial per-channel normalisation (default zeros / ones); pretraining
            overwrites the ``mean`` / ``std`` buffers.
        clip: normalised inputs are clipped to ``[-clip, clip]``.
    """

    def __init__(self, in_channels: int, n_layers: int, features_dim: int = 12, hidden: int = 32,
                 kernel_size: int = 3, mean: Sequence[float] | None = None,
                 std: Sequence[float] | None = None, clip: float = 10.0) -> None:
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"n_layers={n_layers!r} must be >= 1")
        self.in_channels, self.n_layers = int(in_channels), int(n_layers)
        self.features_dim, self.hidden, self.clip = int(features_dim), int(hidden), float(clip)
        mean_t = torch.zeros(in_channels) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        std_t = torch.ones(in_channels) if std is None else torch.as_tensor(std, dtype=torch.float32)
        if mean_t.shape != (in_channels,) or std_t.shape != (in_channels,):
            raise ValueError(f"mean/std must have shape ({in_channels},)")
        self.register_buffer("mean", mean_t.clone())
        self.register_buffer("std", std_t.clone())
        layers: list[nn.Module] = []
        ch = in_channels
        for i in range(n_layers):
            layers += [CausalConv1d(ch, hidden, kernel_size, dilation=min(2**i, 4)), nn.GELU()]
            ch = hidden
        self.convs = nn.Sequential(*layers)
        self.head = nn.Linear(hidden, features_dim)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Per-channel ``(x - mean) / std`` of ``(B, C, T)``, clipped to ``+-clip``."""
        z = (x - self.mean[:, None]) / self.std[:, None]
        return z.clamp(-self.clip, self.clip)

    def step_features(self, x: torch.Tensor) -> torch.Tensor:
        """Features at every time step: ``(B, C, T)`` raw -> ``(B, features_dim, T)``."""
        h = self.convs(self.normalize(x))
        return torch.tanh(self.head(h.transpose(1, 2))).transpose(1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, T)`` raw sensor window -> ``(B, features_dim)`` (the newest step's features).

        Equal to ``step_features(x)[..., -1]``, but each layer is evaluated only at the time steps
        the newest output depends on (for T = 8 and dilations 1, 2, 4, 4: 4 + 2 + 2 + 1 positions
        instead of 4 x 8), each as one matrix product with the layer's kernel spread over those
        positions (:meth:`_layer_matrices`). On these 8-step windows a CPU convolution, or a gather
        of the kernel taps, costs more in per-op overhead than in arithmetic.
        """
        h = self.normalize(x).flatten(1)  # (B, C * T): channel-major, time-minor
        for (matrix, bias), act in zip(self._layer_matrices(x.shape[-1]), self.convs[1::2], strict=True):
            h = act(torch.addmm(bias, h, matrix))  # (B, C_out * |out|), the next layer's input layout
        return torch.tanh(self.head(h))  # the last layer computes only the newest step: (B, hidden)

    def _layer_matrices(self, t: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per layer, ``(M, b)`` with ``conv(h)[:, o, p] = (h.flatten(1) @ M + b)[:, o * |out| + p]``.

        ``M[(c, s), (o, p)]`` is the kernel weight ``W[o, c, k]`` of the tap ``k`` that reads input
        position ``s`` for output position ``p`` (zero where none does; the causal zero padding
        drops out). Built from the weights on each call while they can take gradients; kept, and
        rebuilt only when a weight changes (``_version``), when no gradient can flow (the frozen
        encoders of an SAC update).
        """
        layers = self.convs[::2]
        keep = not (torch.is_grad_enabled() and any(p.requires_grad for p in layers.parameters()))
        if keep:
            key = (t, *((p.data_ptr(), p._version, p.dtype, p.device) for p in layers.parameters()))
            kept = self.__dict__.get("_kept_matrices")
            if kept is not None and kept[0] == key:
                return kept[1]
        matrices = []
        for layer, select in zip(layers, self._tap_selections(t), strict=True):
            select = select.to(layer.weight)
            matrix = torch.einsum("ock,ksp->csop", layer.weight, select).flatten(0, 1).flatten(1)
            matrices.append((matrix, layer.bias.repeat_interleave(select.shape[-1])))
        if keep:
            self.__dict__["_kept_matrices"] = (key, matrices)
        return matrices

    def _tap_selections(self, t: int) -> list[torch.Tensor]:
        """Per layer, the one-hot ``(K, |in|, |out|)``: tap ``k`` of output ``p`` reads input ``s``.

        ``|in|`` are the positions the layer below computed (the whole window for the first
        layer), ``|out|`` the positions the newest output depends on, oldest first; a tap that
        falls in the causal zero padding selects nothing.
        """
        cache = self.__dict__.setdefault("_selection_cache", {})
        if t not in cache:
            layers = list(self.convs[::2])
            needed, plan = [t - 1], []
            for i in range(len(layers) - 1, -1, -1):
                d, k = layers[i].dilation[0], layers[i].kernel_size[0]
                # the first layer reads the whole window, the others what the layer below computed
                inputs = list(range(t)) if i == 0 else sorted(
                    {p - j * d for p in needed for j in range(k) if p - j * d >= 0})
                select = torch.zeros(k, len(inputs), len(needed))
                for out_index, p in enumerate(needed):
                    for tap in range(k):  # weight index k - 1 reads p, index 0 reads p - (k - 1) d
                        s = p - (k - 1 - tap) * d
                        if s >= 0:
                            select[tap, inputs.index(s), out_index] = 1.0
                plan.insert(0, select)
                needed = inputs
            cache[t] = plan
        return cache[t]


class CausalConvAutoencoder(nn.Module):
    """:class:`CausalConvEncoder` plus an MLP decoder reconstructing the normalised window.

    Decoder: ``features_dim`` -> 128 -> 128 -> ``C * T`` (GELU). The loss is the MSE between the
    reconstruction and ``encoder.normalize(x)``, so it is in units of the per-channel std.

    Args:
        in_channels: sensor channels ``C``.
        window: time steps ``T`` (8).
        n_layers: causal conv layers of the encoder.
        features_dim: bottleneck size (12).
        hidden: encoder conv channels.
        decoder_hidden: decoder hidden units.
    """

    def __init__(self, in_channels: int, window: int, n_layers: int, features_dim: int = 12,
                 hidden: int = 32, decoder_hidden: int = 128) -> None:
        super().__init__()
        self.window = int(window)
        self.encoder = CausalConvEncoder(in_channels, n_layers, features_dim, hidden)
        self.decoder = nn.Sequential(
            nn.Linear(features_dim, decoder_hidden), nn.GELU(),
            nn.Linear(decoder_hidden, decoder_hidden), nn.GELU(),
            nn.Linear(decoder_hidden, in_channels * window),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, T)`` raw -> reconstruction of the normalised window ``(B, C, T)``."""
        return self.decoder(self.encoder(x)).view(x.shape[0], -1, self.window)

    def loss(self, x: torch.Tensor) -> torch.Tensor:
        """Reconstruction MSE of ``(B, C, T)`` in normalised units."""
        return F.mse_loss(self(x), self.encoder.normalize(x))


def _window_shape(observation_space: spaces.Dict, key: str, channels: int) -> tuple[int, int]:
    if key not in observation_space.spaces:
        raise ValueError(f"MultimodalExtractor needs the observation key {key!r}; the observation "
                         f"space has {sorted(observation_space.spaces)}")
    shape = observation_space[key].shape
    if shape is None or len(shape) != 2 or shape[0] != channels:
        raise ValueError(f"observation {key!r} must have shape ({channels}, T), got {shape}")
    return int(shape[0]), int(shape[1])


def _resolve_extra_keys(observation_space: spaces.Dict, extra_keys: Sequence[str] | None) -> list[str]:
    allowed = [k for k in observation_space.spaces if k not in STREAM_KEYS]
    if extra_keys is None:
        return allowed
    if isinstance(extra_keys, str):
        extra_keys = [extra_keys]
    bad = [k for k in extra_keys if k not in allowed]
    if bad:
        raise ValueError(f"unknown extra_keys {bad}; allowed keys: {allowed}")
    return list(extra_keys)


class MultimodalExtractor(BaseFeaturesExtractor):
    """SB3 features extractor for the insertion envs' Dict observations.

    Streams (in this order in the output): ``vision`` (only if ``stereo`` is in the space),
    ``ft``, ``proprio``, then each extra key flattened (``pose``, ``plan_action``, the one-hot
    ``contact_phase``; SB3's ``preprocess_obs`` has already cast and one-hot encoded them).
    ``stream_dims`` maps stream name -> size; ``features_dim`` is their sum.

    Args:
        observation_space: the env's Dict observation space.
        vision_dim: vision features (50).
        ft_dim: force/torque features (12).
        proprio_dim: proprioception features (12).
        extra_keys: extra observation keys appended flattened; ``None`` = every key other than
            ``stereo`` / ``ft`` / ``proprio``; ``[]`` = none.
        augment: DrQ random shift on the images in training mode.
        pad: the random shift's padding in pixels.
        encoder_weights: a file written by
            :func:`~embodied_algos.residual_sac.pretrain.pretrain_encoders` (or ``"rj45"`` /
            ``"sfp"`` for the weights shipped with the package) to initialise the force/torque
            and proprioception encoders, normalisation included.
        freeze_encoders: keep the force/torque and proprioception encoders fixed (no gradient,
            always in eval mode).
        encoder_hidden: conv channels of the causal encoders (must match the weights file).
        pose_units: ``(metres, radians)``: feed ``pose`` as ``symlog(pose / unit)`` (position
            components over the first, rotation over the second; ``symlog(x) = sign(x) ln(1 + |x|)``)
            instead of raw metres and radians. The clearances are fractions of a millimetre, and a
            raw input of 0.0005 barely moves an MLP with standard initialisation; ``(0.001, 0.01)``
            resolves 0.1 mm and 0.1 degree near the seat and still compresses the 0.3 m of the
            approach to ~6. ``None`` (the default): the raw pose. In the vision route, where the
            observation has ``vision_features`` instead of ``pose``, the units apply to the
            features' first 6 values: the pose estimate of the ``"pose"`` encoder design, in
            state mode's units (:class:`ResidualSAC` refuses them over another design).
    """

    def __init__(self, observation_space: gym.spaces.Dict, vision_dim: int = 50, ft_dim: int = 12,
                 proprio_dim: int = 12, extra_keys: Sequence[str] | None = None,
                 augment: bool = True, pad: int = 4, encoder_weights: str | Path | None = None,
                 freeze_encoders: bool = False, encoder_hidden: int = 32,
                 pose_units: Sequence[float] | None = None) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(f"MultimodalExtractor needs a Dict observation space, got "
                             f"{type(observation_space).__name__}")
        windows = {"ft": _window_shape(observation_space, "ft", 6),
                   "proprio": _window_shape(observation_space, "proprio", 7)}
        ft_c, pr_c = windows["ft"][0], windows["proprio"][0]
        extras = _resolve_extra_keys(observation_space, extra_keys)
        dims: dict[str, int] = {}
        if "stereo" in observation_space.spaces:
            dims["vision"] = int(vision_dim)
        dims["ft"], dims["proprio"] = int(ft_dim), int(proprio_dim)
        for k in extras:
            dims[k] = int(get_flattened_obs_dim(observation_space[k]))
        super().__init__(observation_space, features_dim=sum(dims.values()))
        self.pose_units = _check_pose_units(pose_units, extras)
        #: the key whose first 6 values ``pose_units`` scales (None without ``pose_units``)
        self.pose_key = (None if self.pose_units is None
                         else POSE_KEY if POSE_KEY in extras else VISION_FEATURES_KEY)
        self.stream_dims = dims
        self.extra_keys = extras
        self.freeze_encoders = bool(freeze_encoders)
        self.vision = (VisionEncoder(observation_space["stereo"].shape, vision_dim, augment=augment,
                                     pad=pad) if "vision" in dims else None)
        self.ft_encoder = CausalConvEncoder(ft_c, FT_LAYERS, ft_dim, encoder_hidden,
                                            std=FT_DEFAULT_STD)
        self.proprio_encoder = CausalConvEncoder(pr_c, PROPRIO_LAYERS, proprio_dim, encoder_hidden)
        if encoder_weights is not None:
            path = encoder_weights
            if isinstance(path, str) and path in ("rj45", "sfp"):
                path = shipped_weights(path)
            meta = load_encoder_weights(self, path)
            # the causal convs fit any window length, so the file's shapes alone cannot tell
            for name, trained in (meta.get("dims") or {}).items():
                if name in windows and tuple(trained) != windows[name]:
                    raise ValueError(
                        f"{str(path)!r} was pretrained on {name} windows of shape {tuple(trained)} (channels, "
                        f"steps), but the observation's {name!r} is {windows[name]}: use frame_stack="
                        f"{trained[1]} or weights pretrained on these windows")
        if self.freeze_encoders:
            for enc in (self.ft_encoder, self.proprio_encoder):
                enc.requires_grad_(False)
                enc.eval()

    def train(self, mode: bool = True) -> MultimodalExtractor:
        """Set training mode; frozen encoders stay in eval mode."""
        super().train(mode)
        if self.freeze_encoders:
            self.ft_encoder.eval()
            self.proprio_encoder.eval()
        return self

    def share_frozen_cache(self, other: MultimodalExtractor) -> None:
        """Use ``other``'s frozen-feature cache (both must hold the same frozen encoders)."""
        if not (self.freeze_encoders and other.freeze_encoders):
            raise ValueError("only extractors with frozen encoders can share their feature cache")
        self.__dict__["_feature_cache"] = other.__dict__.setdefault("_feature_cache", {})

    def _frozen_features(self, name: str, encoder: nn.Module, x: torch.Tensor) -> torch.Tensor:
        # A frozen encoder is a fixed function, and one SAC update feeds the same batch tensor
        # to it several times (actor, critic, critic at pi(s); actor at s'): remember the last
        # two inputs by identity (the cache holds them, so their memory cannot be reused) and
        # version (an in-place change invalidates). This halves the update's encoder cost.
        cache = self.__dict__.setdefault("_feature_cache", {}).setdefault(name, [])
        for entry in cache:
            if entry[0] is x and entry[1] == x._version:
                return entry[2]
        with torch.no_grad():
            out = encoder(x)
        cache.insert(0, (x, x._version, out))
        del cache[2:]
        return out

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """Preprocessed Dict observations -> ``(B, features_dim)``."""
        parts = []
        if self.vision is not None:
            parts.append(self.vision(observations["stereo"]))
        for name, encoder in (("ft", self.ft_encoder), ("proprio", self.proprio_encoder)):
            x = observations[name].float()
            parts.append(self._frozen_features(name, encoder, x) if self.freeze_encoders else encoder(x))
        for k in self.extra_keys:
            obs = observations[k].reshape(observations[k].shape[0], -1).float()
            if k == self.pose_key:
                x = obs[:, :POSE_DIMS] / self.pose_units.to(obs.device)
                obs = torch.cat([torch.sign(x) * torch.log1p(x.abs()), obs[:, POSE_DIMS:]], dim=1)
            parts.append(obs)
        return torch.cat(parts, dim=1)


def _check_pose_units(pose_units: Sequence[float] | None, extras: Sequence[str]) -> torch.Tensor | None:
    """The ``(6,)`` divisor of the pose (3 x metres, 3 x radians), or None for the raw pose.

    The pose is ``pose`` or, in the vision route, the first 6 values of ``vision_features``.
    """
    if pose_units is None:
        return None
    try:
        units = [float(u) for u in pose_units]
    except (TypeError, ValueError):
        units = []
    if len(units) != 2 or not all(math.isfinite(u) and u > 0 for u in units):
        raise ValueError(f"pose_units={pose_units!r} must be two positive numbers (metres, radians)")
    if POSE_KEY not in extras and VISION_FEATURES_KEY not in extras:
        raise ValueError(f"pose_units={pose_units!r} is set, but the observation has neither a {POSE_KEY!r} nor "
                         f"a {VISION_FEATURES_KEY!r} key among the extractor's extra keys {list(extras)}")
    return torch.tensor([units[0]] * 3 + [units[1]] * 3)


def _encoders_of(target: Any) -> dict[str, CausalConvEncoder]:
    if isinstance(target, Mapping):
        encoders = dict(target)
    else:
        encoders = {"ft": getattr(target, "ft_encoder", None),
                    "proprio": getattr(target, "proprio_encoder", None)}
    bad = [k for k in MODALITIES if not isinstance(encoders.get(k), CausalConvEncoder)]
    if bad:
        raise ValueError(f"expected a MultimodalExtractor or a dict with CausalConvEncoder values "
                         f"for {list(MODALITIES)}; missing or wrong: {bad}")
    return encoders


def load_encoder_weights(extractor_or_encoders: Any, path: str | Path) -> dict:
    """Load a :func:`~embodied_algos.residual_sac.pretrain.pretrain_encoders` file into a ``MultimodalExtractor`` or encoders dict.

    Args:
        extractor_or_encoders: a ``MultimodalExtractor`` (its ``ft_encoder`` /
            ``proprio_encoder``) or ``{"ft": CausalConvEncoder, "proprio": CausalConvEncoder}``.
        path: the weights file.

    Returns:
        The file's ``meta`` dict.

    Raises:
        ValueError: the file does not exist or is not a weights file, or its keys or tensor
            shapes do not match the encoders (e.g. another window size or layer count).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"encoder weights file {str(path)!r} does not exist")
    encoders = _encoders_of(extractor_or_encoders)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise ValueError(f"{str(path)!r} is not a readable encoder weights file: {exc}") from exc
    if not isinstance(blob, dict) or any(k not in blob for k in MODALITIES):
        keys = sorted(blob) if isinstance(blob, dict) else type(blob).__name__
        raise ValueError(f"{str(path)!r} must hold the keys {list(MODALITIES)} (+ 'meta'); "
                         f"found {keys}")
    for name in MODALITIES:
        own = encoders[name].state_dict()
        state = blob[name]
        if not isinstance(state, Mapping):
            raise ValueError(f"{str(path)!r}: entry {name!r} is not a state dict")
        missing, unexpected = sorted(set(own) - set(state)), sorted(set(state) - set(own))
        if missing or unexpected:
            raise ValueError(f"{str(path)!r}: {name} encoder keys do not match; missing "
                             f"{missing}, unexpected {unexpected}")
        wrong = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(v.shape)}"
                 for k, v in own.items() if tuple(state[k].shape) != tuple(v.shape)]
        if wrong:
            raise ValueError(f"{str(path)!r}: {name} encoder shapes do not match ({'; '.join(wrong)})"
                             f"; the file's meta: {blob.get('meta', {}).get('dims')}, layers "
                             f"{blob.get('meta', {}).get('n_layers')}")
    for name in MODALITIES:
        encoders[name].load_state_dict(blob[name])
    return dict(blob.get("meta", {}))
