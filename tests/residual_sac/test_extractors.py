"""MultimodalExtractor, its encoders and the autoencoder pretraining, on the real insertion env."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.preprocessing import preprocess_obs

import embodied_envs  # noqa: F401  (registers the env ids)
from embodied_algos.residual_sac.extractors import (
    CausalConvAutoencoder,
    CausalConvEncoder,
    MultimodalExtractor,
    RandomShift,
    VisionEncoder,
    shipped_weights,
)
from embodied_algos.residual_sac.pretrain import (
    collect_planner_rollouts,
    load_encoder_weights,
    pretrain_encoders,
    train_autoencoders,
)

torch.set_num_threads(1)
RJ45 = "embodied_envs/RJ45Insertion-v0"
TINY = {"horizon": 100}  # short episodes keep the rollouts to ~1 s each


@pytest.fixture(scope="module")
def obs_spaces() -> dict[str, spaces.Dict]:
    """The real env's observation spaces in both modes (nothing is rendered)."""
    out = {}
    for mode in ("pixels", "state"):
        env = gym.make(RJ45, obs_mode=mode)
        out[mode] = env.observation_space
        env.close()
    return out


@pytest.fixture(scope="module")
def rollouts() -> tuple[np.ndarray, np.ndarray]:
    """Two short planner episodes of real ft / proprio windows."""
    return collect_planner_rollouts(RJ45, 2, seed=0, env_kwargs=TINY, progress=False)


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> tuple:
    """A real (tiny) pretraining run: 2 episodes, 2 epochs."""
    path = tmp_path_factory.mktemp("enc") / "rj45_encoders.pt"
    metrics = pretrain_encoders(RJ45, path, n_episodes=2, epochs=2, batch_size=16, lr=1e-2,
                                seed=0, env_kwargs=TINY, progress=False, action_noise=0.0)
    return path, metrics


def batch(space: spaces.Dict, n: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    """``n`` samples of ``space``, stacked and preprocessed the way SB3 does it."""
    space.seed(seed)
    samples = [space.sample() for _ in range(n)]
    obs = {k: torch.as_tensor(np.stack([s[k] for s in samples])) for k in space.spaces}
    return preprocess_obs(obs, space)


def state_batch(n: int = 4) -> dict[str, torch.Tensor]:
    """``n`` real state-mode observations (planner-driven) preprocessed by SB3."""
    env = gym.make(RJ45, obs_mode="state", **TINY)
    obs, _ = env.reset(seed=1)
    samples = [obs]
    for _ in range(n - 1):
        obs, *_ = env.step(obs["plan_action"])
        samples.append(obs)
    space = env.observation_space
    env.close()
    stacked = {k: torch.as_tensor(np.stack([s[k] for s in samples])) for k in space.spaces}
    return preprocess_obs(stacked, space)


# ----------------------------------------------------------------------------- shapes


def test_pixel_mode_streams(obs_spaces):
    space = obs_spaces["pixels"]
    ext = MultimodalExtractor(space)
    assert ext.stream_dims == {"vision": 50, "ft": 12, "proprio": 12, "contact_phase": 2,
                               "plan_action": 6}
    assert ext.features_dim == 82
    feats = ext(batch(space))
    assert feats.shape == (3, 82) and torch.isfinite(feats).all()
    # the vision part is LayerNorm + tanh: bounded and not constant across samples
    vision = feats[:, :50]
    assert vision.abs().max() <= 1 and vision.std(0).mean() > 1e-3


def test_state_mode_streams(obs_spaces):
    space = obs_spaces["state"]
    ext = MultimodalExtractor(space)
    assert ext.vision is None
    assert ext.stream_dims == {"ft": 12, "proprio": 12, "contact_phase": 2, "plan_action": 6,
                               "pose": 6}
    obs = state_batch()
    feats = ext(obs)
    assert feats.shape == (4, 38) == (4, ext.features_dim)
    # extras are appended verbatim (flattened, one-hot for the phase)
    assert torch.equal(feats[:, -6:], obs["pose"])
    assert MultimodalExtractor(space, extra_keys=[]).features_dim == 24
    only_pose = MultimodalExtractor(space, extra_keys=["pose"])
    assert only_pose.stream_dims == {"ft": 12, "proprio": 12, "pose": 6}


def test_pose_units_feed_a_symlog_of_the_pose_in_those_units(obs_spaces):
    space = obs_spaces["state"]
    obs = state_batch()
    obs["pose"] = torch.tensor([[0.0005, -0.002, 0.3, 0.01, -0.026, 0.0]] * 4)
    feats = MultimodalExtractor(space, pose_units=(0.001, 0.01))(obs)[:, -6:]
    expected = torch.tensor([np.log1p(0.5), -np.log1p(2.0), np.log1p(300.0), np.log1p(1.0), -np.log1p(2.6), 0.0])
    torch.testing.assert_close(feats, expected.float().expand(4, 6))
    for bad in ((0.001,), (0.001, 0.0), "mm", (0.001, float("nan"))):
        with pytest.raises(ValueError, match="pose_units=.* must be two positive numbers"):
            MultimodalExtractor(space, pose_units=bad)
    with pytest.raises(ValueError, match="neither a 'pose' nor a 'vision_features' key"):
        MultimodalExtractor(space, extra_keys=["plan_action"], pose_units=(0.001, 0.01))


def test_stereo_channels_are_camera_frame_rgb():
    enc = VisionEncoder((2, 8, 84, 84, 3))
    assert enc.convs[0].in_channels == 48 and enc.convs[0].stride == (2, 2)
    assert sum(isinstance(m, torch.nn.Conv2d) for m in enc.convs) == 4
    from embodied_algos.residual_sac.extractors import stack_stereo

    x = torch.zeros(1, 2, 8, 84, 84, 3)
    x[0, 1, 7, :, :, 2] = 1.0  # right camera, newest frame, blue
    stacked = stack_stereo(x)
    assert stacked.shape == (1, 48, 84, 84)
    assert stacked[0].sum((1, 2)).nonzero().flatten().tolist() == [1 * 24 + 7 * 3 + 2]


def test_pixels_are_normalised_inside(obs_spaces):
    obs = batch(obs_spaces["pixels"], n=2)
    assert obs["stereo"].dtype == torch.float32 and obs["stereo"].max() > 200  # SB3: raw 0..255
    enc = VisionEncoder((2, 8, 84, 84, 3)).eval()
    seen = []
    enc.convs[0].register_forward_pre_hook(lambda _m, args: seen.append(args[0]))
    enc(obs["stereo"])
    from embodied_algos.residual_sac.extractors import stack_stereo

    torch.testing.assert_close(seen[0], stack_stereo(obs["stereo"]) / 255.0 - 0.5)
    assert seen[0].min() >= -0.5 and seen[0].max() <= 0.5


# ----------------------------------------------------------------------------- augmentation


def test_random_shift_train_vs_eval():
    torch.manual_seed(0)
    x = torch.rand(8, 5, 84, 84)
    shift = RandomShift(pad=4)
    shift.train()
    y = shift(x)
    assert y.shape == x.shape and not torch.equal(y, x)
    # every sample is an exact integer shift of the replicate-padded input, within +-pad
    padded = torch.nn.functional.pad(x, (4, 4, 4, 4), mode="replicate")
    offsets = set()
    for b in range(8):
        hits = [(dy, dx) for dy in range(9) for dx in range(9)
                if torch.equal(y[b], padded[b, :, dy:dy + 84, dx:dx + 84])]
        assert len(hits) == 1
        offsets.add(hits[0])
    assert len(offsets) > 1  # per-sample offsets, not one shift for the batch
    shift.eval()
    assert torch.equal(shift(x), x)


def test_extractor_augments_only_in_training(obs_spaces):
    space = obs_spaces["pixels"]
    torch.manual_seed(0)
    obs = batch(space, n=2)
    ext = MultimodalExtractor(space)
    ext.train()
    assert not torch.allclose(ext(obs)[:, :50], ext(obs)[:, :50])
    ext.eval()
    assert torch.equal(ext(obs), ext(obs))
    no_aug = MultimodalExtractor(space, augment=False).train()
    assert torch.equal(no_aug(obs), no_aug(obs))


# ----------------------------------------------------------------------------- causality


@pytest.mark.parametrize("channels,n_layers", [(6, 4), (7, 5)])
def test_causal_encoder_is_causal(channels, n_layers):
    torch.manual_seed(0)
    enc = CausalConvEncoder(channels, n_layers)
    assert sum(isinstance(m, torch.nn.Conv1d) for m in enc.modules()) == n_layers
    x = torch.randn(3, channels, 8)
    base = enc.step_features(x)
    assert base.shape == (3, 12, 8)
    for t0 in range(8):
        x2 = x.clone()
        x2[:, :, t0] += 3.0
        out = enc.step_features(x2)
        assert torch.equal(out[..., :t0], base[..., :t0]), f"step < {t0} saw step {t0}"
        assert not torch.allclose(out[..., t0], base[..., t0])
    # the window feature (newest step) sees the oldest step: receptive field >= 8
    x3 = x.clone()
    x3[:, :, 0] += 3.0
    assert not torch.allclose(enc(x3), enc(x))
    # ... and the newest step
    x4 = x.clone()
    x4[:, :, -1] += 3.0
    assert not torch.allclose(enc(x4), enc(x))
    # forward evaluates only the positions the newest step depends on: the same numbers
    assert enc(x).shape == (3, 12)
    torch.testing.assert_close(enc(x), base[..., -1], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("channels,n_layers,window", [(6, 4, 8), (7, 5, 8), (3, 3, 5), (2, 1, 1), (4, 6, 12)])
def test_newest_step_forward_equals_full_evaluation(channels, n_layers, window):
    torch.manual_seed(1)
    enc = CausalConvEncoder(channels, n_layers, hidden=16)
    x = 3 * torch.randn(4, channels, window, requires_grad=True)
    torch.testing.assert_close(enc(x), enc.step_features(x)[..., -1], rtol=1e-5, atol=1e-6)
    g_fast = torch.autograd.grad(enc(x).sum(), x)[0]
    g_full = torch.autograd.grad(enc.step_features(x)[..., -1].sum(), x)[0]
    torch.testing.assert_close(g_fast, g_full, rtol=1e-4, atol=1e-6)


def test_kept_layer_matrices_follow_a_weight_change():
    torch.manual_seed(2)
    enc = CausalConvEncoder(6, 4).requires_grad_(False)
    x = torch.randn(5, 6, 8)
    with torch.no_grad():
        before = enc(x)
        assert enc(x) is not before and torch.equal(enc(x), before)  # the kept matrices give the same
        enc.convs[2].weight.mul_(0.5)  # an in-place change, as an optimiser step or load_state_dict makes
        after = enc(x)
    assert not torch.allclose(after, before)
    torch.testing.assert_close(after, enc.step_features(x)[..., -1], rtol=1e-5, atol=1e-6)


# ----------------------------------------------------------------------------- pretraining


def test_rollouts_are_real_and_deterministic(rollouts):
    ft, proprio = rollouts
    assert ft.shape[1:] == (6, 8) and proprio.shape[1:] == (7, 8)
    assert len(ft) == len(proprio) == 2 * 101  # reset obs + 100 steps per episode
    assert ft.dtype == np.float32 and np.isfinite(ft).all()
    # the arm moves: joint angles are not constant, oldest-first windows shift by one step
    assert proprio.std(axis=(0, 2)).max() > 1e-3
    np.testing.assert_array_equal(proprio[10, :, :-1], proprio[9, :, 1:])
    again = collect_planner_rollouts(RJ45, 1, seed=0, env_kwargs=TINY, progress=False)
    np.testing.assert_array_equal(again[0], ft[:101])
    # with action noise: episode 0 is the pure planner (noise cycle 0, 0.5, 1), episode 1 is not
    noisy = collect_planner_rollouts(RJ45, 2, seed=0, env_kwargs=TINY, progress=False,
                                     action_noise=0.5)
    np.testing.assert_array_equal(noisy[1][:101], proprio[:101])
    # (the noisy episode may also end early, on a success or a stop: then it differs in length)
    assert noisy[1].shape != proprio.shape or not np.allclose(noisy[1][101:], proprio[101:])


def test_autoencoder_training_reduces_reconstruction_error(rollouts):
    ft, proprio = rollouts
    models, metrics = train_autoencoders(ft, proprio, epochs=2, batch_size=16, lr=1e-2, seed=0,
                                         progress=False)
    for name, x in (("ft", ft), ("proprio", proprio)):
        model = models[name]
        assert isinstance(model, CausalConvAutoencoder)
        data = torch.from_numpy(x)
        # normalisation is fitted to the data
        z = model.encoder.normalize(data)
        assert abs(float(z.mean())) < 0.5
        untrained = CausalConvAutoencoder(x.shape[1], 8, model.encoder.n_layers)
        untrained.encoder.load_state_dict({**untrained.encoder.state_dict(),
                                           "mean": model.encoder.mean, "std": model.encoder.std})
        with torch.no_grad():
            assert float(model.loss(data)) < 0.8 * float(untrained.loss(data))
        m = metrics[name]
        assert m["train_mse"] < 0.8 * m["initial_train_mse"]
        assert m["initial_val_mse"] > 0 and np.isfinite(m["val_mse"])  # held out: too few to improve
        assert m["n_val"] == 21 and m["n_train"] == 181
    _, again = train_autoencoders(ft, proprio, epochs=2, batch_size=16, lr=1e-2, seed=0,
                                  progress=False)
    assert again == metrics  # seeded


def test_pretrained_file_loads_into_extractor(weights, obs_spaces):
    path, metrics = weights
    blob = torch.load(path, weights_only=True)
    assert set(blob) == {"ft", "proprio", "meta"}
    meta = blob["meta"]
    assert meta["env_id"] == RJ45 and meta["n_windows"] == 202
    assert meta["dims"] == {"ft": [6, 8], "proprio": [7, 8]}
    assert meta["n_layers"] == {"ft": 4, "proprio": 5}
    assert json.loads(path.with_suffix(".json").read_text())["metrics"]["ft"] == metrics["ft"]
    for name in ("ft", "proprio"):
        assert metrics[name]["train_mse"] < 0.8 * metrics[name]["initial_train_mse"]
    for mode in ("pixels", "state"):
        ext = MultimodalExtractor(obs_spaces[mode], encoder_weights=str(path))
        for name, enc in (("ft", ext.ft_encoder), ("proprio", ext.proprio_encoder)):
            for k, v in enc.state_dict().items():
                assert torch.equal(v, blob[name][k]), (mode, name, k)
        assert not torch.equal(ext.ft_encoder.std, torch.tensor([20.0] * 3 + [2.0] * 3))
    # a fresh extractor's encoders differ from the pretrained ones
    fresh = MultimodalExtractor(obs_spaces["state"])
    assert not torch.equal(fresh.ft_encoder.head.weight, blob["ft"]["head.weight"])


# ----------------------------------------------------------------------------- freezing


def _grads(module: torch.nn.Module) -> list[torch.Tensor | None]:
    return [p.grad for p in module.parameters()]


def test_frozen_encoders_get_no_gradient(obs_spaces, weights):
    space = obs_spaces["pixels"]
    obs = batch(space, n=2)
    frozen = MultimodalExtractor(space, encoder_weights=weights[0], freeze_encoders=True)
    frozen.train()
    assert not frozen.ft_encoder.training and not frozen.proprio_encoder.training
    assert frozen.vision.training
    frozen(obs).pow(2).sum().backward()
    for enc in (frozen.ft_encoder, frozen.proprio_encoder):
        assert all(g is None for g in _grads(enc))
        assert not any(p.requires_grad for p in enc.parameters())
    assert all(g is not None for g in _grads(frozen.vision))

    tuned = MultimodalExtractor(space, encoder_weights=weights[0])
    tuned.train()
    assert tuned.ft_encoder.training
    tuned(obs).pow(2).sum().backward()
    for enc in (tuned.ft_encoder, tuned.proprio_encoder):
        grads = _grads(enc)
        assert all(g is not None for g in grads) and any(g.abs().sum() > 0 for g in grads)


def test_frozen_encoders_stay_fixed_in_sac(weights):
    env = gym.make(RJ45, obs_mode="state", **TINY)
    kwargs = {"encoder_weights": str(weights[0]), "freeze_encoders": True}
    model = SAC("MultiInputPolicy", env, buffer_size=100, learning_starts=8, batch_size=8,
                policy_kwargs={"features_extractor_class": MultimodalExtractor,
                               "features_extractor_kwargs": kwargs, "net_arch": [32, 32]},
                seed=0, device="cpu")
    ext = model.critic.features_extractor
    before = {k: v.clone() for k, v in ext.ft_encoder.state_dict().items()}
    q_before = model.critic.q_networks[0][0].weight.clone()
    model.learn(16)
    env.close()
    for k, v in ext.ft_encoder.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert not torch.equal(model.critic.q_networks[0][0].weight, q_before)


# ----------------------------------------------------------------------------- errors


def _save_fresh(path, ft_channels=6, proprio_channels=7, **extra):
    blob = {"ft": CausalConvEncoder(ft_channels, 4).state_dict(),
            "proprio": CausalConvEncoder(proprio_channels, 5).state_dict(), **extra}
    torch.save(blob, path)
    return path


def test_missing_keys_and_bad_extra_keys(obs_spaces):
    space = obs_spaces["state"]
    no_ft = spaces.Dict({k: v for k, v in space.spaces.items() if k != "ft"})
    with pytest.raises(ValueError, match="'ft'"):
        MultimodalExtractor(no_ft)
    no_proprio = spaces.Dict({k: v for k, v in space.spaces.items() if k != "proprio"})
    with pytest.raises(ValueError, match="'proprio'"):
        MultimodalExtractor(no_proprio)
    bad_shape = spaces.Dict({**space.spaces, "ft": spaces.Box(-1, 1, (3, 8), np.float32)})
    with pytest.raises(ValueError, match=r"\(6, T\)"):
        MultimodalExtractor(bad_shape)
    with pytest.raises(ValueError, match=r"unknown extra_keys \['joint_vel'\]; allowed keys: "
                                         r"\['contact_phase', 'plan_action', 'pose'\]"):
        MultimodalExtractor(space, extra_keys=["pose", "joint_vel"])
    with pytest.raises(ValueError, match="allowed keys"):
        MultimodalExtractor(space, extra_keys=["ft"])  # a stream, not an extra


def test_bad_weight_files(obs_spaces, tmp_path):
    space = obs_spaces["state"]
    with pytest.raises(ValueError, match="does not exist"):
        MultimodalExtractor(space, encoder_weights=tmp_path / "nope.pt")
    swapped = _save_fresh(tmp_path / "swapped.pt", ft_channels=7, proprio_channels=6)
    with pytest.raises(ValueError, match="ft encoder shapes do not match"):
        MultimodalExtractor(space, encoder_weights=swapped)
    only_ft = tmp_path / "only_ft.pt"
    torch.save({"ft": CausalConvEncoder(6, 4).state_dict()}, only_ft)
    with pytest.raises(ValueError, match=r"must hold the keys \['ft', 'proprio'\]"):
        MultimodalExtractor(space, encoder_weights=only_ft)
    wrong_layers = tmp_path / "wrong_layers.pt"
    torch.save({"ft": CausalConvEncoder(6, 5).state_dict(),
                "proprio": CausalConvEncoder(7, 5).state_dict()}, wrong_layers)
    with pytest.raises(ValueError, match="ft encoder keys do not match"):
        MultimodalExtractor(space, encoder_weights=wrong_layers)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable encoder weights file"):
        MultimodalExtractor(space, encoder_weights=garbage)
    good = _save_fresh(tmp_path / "good.pt")
    with pytest.raises(ValueError, match="shapes do not match"):
        MultimodalExtractor(space, encoder_weights=good, encoder_hidden=16)
    # the good file loads, and so does a plain dict of encoders
    MultimodalExtractor(space, encoder_weights=good)
    encs = {"ft": CausalConvEncoder(6, 4), "proprio": CausalConvEncoder(7, 5)}
    load_encoder_weights(encs, good)
    with pytest.raises(ValueError, match="missing or wrong"):
        load_encoder_weights({"ft": encs["ft"]}, good)


@pytest.mark.parametrize("task,env_id", [("rj45", RJ45), ("sfp", "embodied_envs/SFPInsertion-v0")])
def test_shipped_weights_load(obs_spaces, task, env_id):
    ext = MultimodalExtractor(obs_spaces["state"], encoder_weights=task)
    meta = load_encoder_weights(ext, shipped_weights(task))
    assert meta["env_id"] == env_id
    for name in ("ft", "proprio"):
        assert meta["metrics"][name]["val_mse"] < 0.5 * meta["metrics"][name]["mean_predictor_val_mse"]
    with pytest.raises(ValueError, match="available: \\['rj45', 'sfp'\\]"):
        shipped_weights("usb")


def test_frozen_feature_cache_is_exact_and_invalidated(obs_spaces, weights, rollouts):
    space = obs_spaces["state"]
    frozen = MultimodalExtractor(space, encoder_weights=weights[0], freeze_encoders=True)
    fresh = MultimodalExtractor(space, encoder_weights=weights[0], freeze_encoders=False)
    space.seed(0)
    obs = {k: torch.as_tensor(np.stack([space[k].sample() for _ in range(5)])) for k in ("proprio", "pose", "plan_action")}
    # real force windows with the largest forces: a uniform sample of the +-1000 N box is so far
    # outside the encoder's normalisation that every input clips, and halving it (below) changed
    # nothing in about 1 draw in 60
    ft = rollouts[0]
    obs["ft"] = torch.as_tensor(ft[np.argsort(-np.abs(ft).sum(axis=(1, 2)))[:5]].copy())
    obs["contact_phase"] = torch.nn.functional.one_hot(torch.tensor([0, 1, 1, 0, 1]), 2).float()
    first = frozen(obs)
    assert torch.equal(first, frozen(obs))  # served from the cache
    torch.testing.assert_close(first, fresh(obs).detach())
    obs["ft"].mul_(0.5)  # in place: the cached features must not be reused
    torch.testing.assert_close(frozen(obs), fresh(obs).detach())
    assert not torch.equal(frozen(obs), first)


def test_target_critic_reuses_the_frozen_features(obs_spaces, weights):
    from gymnasium import spaces as gspaces

    from embodied_algos.residual_sac.policies import DrQSACPolicy

    space = obs_spaces["state"]
    policy = DrQSACPolicy(space, gspaces.Box(-1, 1, (6,)), lambda _: 1e-3, net_arch=[32, 32],
                          features_extractor_kwargs=dict(encoder_weights=weights[0], freeze_encoders=True))
    online, target = policy.critic.features_extractor, policy.critic_target.features_extractor
    assert online is not target
    obs = {k: torch.as_tensor(np.stack([space[k].sample() for _ in range(4)])) for k in ("ft", "proprio", "pose", "plan_action")}
    obs["contact_phase"] = torch.nn.functional.one_hot(torch.tensor([0, 1, 1, 0]), 2).float()
    from_online = online(obs)
    cached = target(obs)  # served from the online extractor's cache
    target.__dict__["_feature_cache"] = {}
    torch.testing.assert_close(cached, target(obs))  # what the target computes itself
    torch.testing.assert_close(cached, from_online)
    fine_tuned = MultimodalExtractor(space, encoder_weights=weights[0], freeze_encoders=False)
    with pytest.raises(ValueError, match="frozen"):
        fine_tuned.share_frozen_cache(online)
