"""The vision route: shipped stereo encoder weights, the vision-feature envs, their errors, the
pretraining and an SAC update on the features."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

import embodied_envs  # noqa: F401  (registers the env ids)
from embodied_algos import cli
from embodied_algos.residual_sac import ResidualSAC
from embodied_algos.residual_sac.extractors import MultimodalExtractor
from embodied_algos.residual_sac.pretrain_vision import (
    collect_vision_frames,
    pose_errors,
    pretrain_vision_encoder,
    ridge_probe,
)
from embodied_algos.residual_sac.vision import (
    FEATURES_KEY,
    InsertionVisionEnv,
    StereoAutoencoder,
    StereoPoseEncoder,
    load_vision_encoder,
    save_vision_encoder,
    shipped_vision_weights,
)
from embodied_envs.registration import INSERTION_VISION_ENV_IDS

torch.set_num_threads(1)
RJ45_VISION = "embodied_envs/RJ45InsertionVision-v0"
#: the documented feature size of the shipped weights: pose estimate (6) + bottleneck (16)
SHIPPED_FEATURES_DIM = 22


@pytest.mark.parametrize("env_id,task", sorted(INSERTION_VISION_ENV_IDS.items()))
def test_shipped_weights_load_and_give_the_documented_features(env_id, task):
    path = shipped_vision_weights(task)
    assert path.stat().st_size < 1_000_000  # small, as the F/T and proprio weights
    enc = load_vision_encoder(task)
    assert enc.design == "pose" and enc.features_dim == SHIPPED_FEATURES_DIM
    assert enc.in_shape == (2, 1, 84, 84, 3)
    assert not any(p.requires_grad for p in enc.parameters()) and not enc.training
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["env_id"] == env_id and meta["features_dim"] == SHIPPED_FEATURES_DIM
    assert meta["data"]["heldout_seeds"][0] >= 100_000  # scored on episodes it never saw
    # the estimate carries information: far better than the mean pose on the held-out frames
    head, const = meta["heldout_errors"]["pose_head"]["all"], meta["reference_errors"]["mean_pose"]["all"]
    assert head["pos_mm_mean"] < 0.5 * const["pos_mm_mean"]
    env = gym.make(env_id)
    try:
        assert env.observation_space[FEATURES_KEY].shape == (SHIPPED_FEATURES_DIM,)
        assert "stereo" not in env.observation_space.spaces and "pose" not in env.observation_space.spaces
        obs, _ = env.reset(seed=3)
        assert obs[FEATURES_KEY].shape == (SHIPPED_FEATURES_DIM,) and obs[FEATURES_KEY].dtype == np.float32
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_features_are_the_encoder_on_the_newest_frame_and_track_the_pose():
    env = gym.make(RJ45_VISION)
    base = env.unwrapped
    try:
        obs, _ = env.reset(seed=0)
        errors = []
        for _ in range(40):
            obs, _, terminated, truncated, _ = env.step(obs["plan_action"])
            frame = torch.from_numpy(base._stereo[None, :, -1:].copy())
            with torch.no_grad():
                expected = base.vision_encoder(frame)[0].numpy()
            np.testing.assert_allclose(obs[FEATURES_KEY], expected, rtol=0, atol=1e-6)
            errors.append(np.abs(obs[FEATURES_KEY][:3] - base.relative_pose("exact")[:3]).max())
            if terminated or truncated:
                break
        # near the end of the approach the estimate is within a few millimetres of the truth
        assert np.median(errors[-10:]) < 0.005
    finally:
        env.close()


def test_same_seed_same_features():
    runs = []
    for _ in range(2):
        env = gym.make(RJ45_VISION)
        obs, _ = env.reset(seed=5)
        feats = [obs[FEATURES_KEY]]
        for _ in range(5):
            obs, *_ = env.step(obs["plan_action"])
            feats.append(obs[FEATURES_KEY])
        env.close()
        runs.append(np.stack(feats))
    np.testing.assert_array_equal(runs[0], runs[1])


def _tiny_weights(tmp_path, name: str, **config) -> str:
    return str(save_vision_encoder(StereoPoseEncoder(**config), tmp_path / name))


def test_missing_or_mismatched_weights_fail_at_construction_naming_file_and_shapes(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(ValueError, match=r"nope\.pt.*does not exist"):
        InsertionVisionEnv("rj45", vision_weights=missing)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match=r"garbage\.pt.*not a readable vision encoder weights file"):
        load_vision_encoder(garbage)
    ft_file = tmp_path / "ft.pt"
    torch.save({"ft": {}, "proprio": {}}, ft_file)
    with pytest.raises(ValueError, match=r"ft\.pt.*must hold the keys \['design', 'config', 'state_dict'\]"):
        load_vision_encoder(ft_file)
    # a file whose tensors do not fit the architecture its config describes
    blob = torch.load(_tiny_weights(tmp_path, "narrow.pt", filters=16), weights_only=True)
    blob["config"]["filters"] = 32
    bad = tmp_path / "mismatch.pt"
    torch.save(blob, bad)
    with pytest.raises(ValueError, match=r"mismatch\.pt.*tower\.0\.weight: file \(16, 3, 3, 3\) vs model \(32, 3, 3, 3\)"):
        InsertionVisionEnv("rj45", vision_weights=bad)
    # stacks of another size than the weights expect: other image size, fewer frames
    with pytest.raises(ValueError, match=r"rj45_vision\.pt.*expects stereo stacks of shape \(2, 1, 84, 84, 3\).*"
                                         r"the env gives \(2, 8, 64, 64, 3\)"):
        InsertionVisionEnv("rj45", image_size=64)
    two = _tiny_weights(tmp_path, "two_frames.pt", in_shape=(2, 2, 84, 84, 3))
    with pytest.raises(ValueError, match=r"two_frames\.pt.*\(2, 2, 84, 84, 3\).*newest 2 frame.*gives \(2, 1, 84, 84, 3\)"):
        InsertionVisionEnv("rj45", vision_weights=two, frame_stack=1)
    with pytest.raises(ValueError, match="obs_mode='state' is not valid for InsertionVisionEnv"):
        gym.make(RJ45_VISION, obs_mode="state")
    with pytest.raises(ValueError, match=r"no shipped vision encoder weights for task='usb'; available: \['rj45', 'sfp'\]"):
        shipped_vision_weights("usb")


def test_a_two_frame_encoder_reads_the_newest_frames(tmp_path):
    path = _tiny_weights(tmp_path, "two.pt", in_shape=(2, 2, 84, 84, 3), latent_dim=0)
    env = InsertionVisionEnv("rj45", vision_weights=path, frame_stack=3)
    try:
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(obs["plan_action"])
        assert obs[FEATURES_KEY].shape == (6,)
        with torch.no_grad():
            expected = env.vision_encoder(torch.from_numpy(env._stereo[None, :, 1:].copy()))[0].numpy()
        np.testing.assert_allclose(obs[FEATURES_KEY], expected, atol=1e-6)
    finally:
        env.close()


def test_pose_units_scale_the_pose_estimate_of_the_vision_features_only(tmp_path):
    env = gym.make(RJ45_VISION)
    try:
        space = env.observation_space
        obs, _ = env.reset(seed=1)
        batch = {k: torch.as_tensor(np.asarray(v))[None].float() for k, v in obs.items()}
        batch["contact_phase"] = torch.nn.functional.one_hot(batch["contact_phase"].long(), 2).float()
        raw, scaled = MultimodalExtractor(space), MultimodalExtractor(space, pose_units=(0.001, 0.01))
        dim = SHIPPED_FEATURES_DIM
        start = list(raw.stream_dims).index(FEATURES_KEY)
        offset = sum(list(raw.stream_dims.values())[:start])
        raw_f, scaled_f = (ext(batch)[0, offset:offset + dim] for ext in (raw, scaled))
        pose = torch.as_tensor(obs[FEATURES_KEY][:6])
        x = pose / torch.tensor([0.001] * 3 + [0.01] * 3)
        torch.testing.assert_close(scaled_f[:6], torch.sign(x) * torch.log1p(x.abs()))
        torch.testing.assert_close(scaled_f[6:], raw_f[6:])  # the bottleneck stays as it is
        assert not torch.allclose(scaled_f[:6], raw_f[:6])
        kwargs = {"features_extractor_kwargs": {"pose_units": (0.001, 0.01)}}
        ResidualSAC("DrQPolicy", env, policy_kwargs=kwargs, buffer_size=10, learning_starts=0)
    finally:
        env.close()
    # an autoencoder's first 6 features are latent values, not a pose: refused, naming the design
    auto = save_vision_encoder(StereoAutoencoder(latent_dim=8), tmp_path / "auto.pt")
    env = gym.make(RJ45_VISION, vision_weights=str(auto))
    try:
        with pytest.raises(ValueError, match=r"only the 'pose' encoder design provides; the env's encoder is \['autoencoder'\]"):
            ResidualSAC("DrQPolicy", env, policy_kwargs=kwargs, buffer_size=10, learning_starts=0)
    finally:
        env.close()


def test_causal_encoder_weights_refuse_windows_of_another_length():
    env = gym.make("embodied_envs/RJ45InsertionState-v0")
    space = env.observation_space
    env.close()
    short = spaces.Dict({**space.spaces, "ft": spaces.Box(-1e3, 1e3, (6, 4), np.float32),
                         "proprio": spaces.Box(-4, 4, (7, 4), np.float32)})
    with pytest.raises(ValueError, match=r"rj45_encoders\.pt.*pretrained on ft windows of shape \(6, 8\).*is \(6, 4\)"):
        MultimodalExtractor(short, encoder_weights="rj45")
    MultimodalExtractor(space, encoder_weights="rj45")  # the matching window loads


def test_pose_errors_in_mm_and_degrees():
    from scipy.spatial.transform import Rotation

    true = np.zeros((4, 6), np.float32)
    true[:, 3:] = Rotation.from_euler("z", [[0], [10], [20], [30]], degrees=True).as_rotvec()
    pred = true.copy()
    pred[:, 0] += 0.001  # 1 mm along l_y
    pred[:, 3:] = (Rotation.from_rotvec(true[:, 3:]) * Rotation.from_euler("x", 2, degrees=True)).as_rotvec()
    err = pose_errors(pred, true, {"first": np.array([True, False, False, False])})
    assert err["all"]["pos_mm_mean"] == pytest.approx(1.0, abs=1e-3)
    assert err["all"]["abs_mm_l_y"] == pytest.approx(1.0, abs=1e-3) and err["all"]["abs_mm_l_x"] == 0
    assert err["all"]["rot_deg_mean"] == pytest.approx(2.0, abs=1e-3)
    assert err["first"]["n"] == 1
    x = np.random.default_rng(0).normal(size=(50, 3))
    y = x @ np.array([[1.0], [2.0], [-1.0]]) + 0.5
    np.testing.assert_allclose(ridge_probe(x, y, alpha=0.0)(x), y, atol=1e-4)


def test_collection_drivers_and_labels():
    data = collect_vision_frames(RJ45_VISION, 4, seed=0, env_kwargs={"horizon": 12}, progress=False)
    n = len(data["frames"])
    assert data["frames"].shape == (n, 2, 84, 84, 3) and data["frames"].dtype == np.uint8
    assert sorted(set(data["mode"].tolist())) == [0, 1, 2, 3] and n == 4 * 13
    # the planner_exact episode's estimate is the truth up to the planner's frames; others differ
    exact, noisy = data["mode"] == 0, data["mode"] == 1
    assert np.abs(data["pose_estimate"][exact] - data["pose"][exact])[:, :3].max() < 1e-4
    assert np.abs(data["pose_estimate"][noisy] - data["pose"][noisy])[:, :3].max() > 1e-4


@pytest.mark.parametrize("design", ["pose", "autoencoder"])
def test_pretraining_writes_loadable_weights_and_its_record(tmp_path, design):
    out = tmp_path / f"{design}.pt"
    meta = pretrain_vision_encoder(RJ45_VISION, out, design=design, n_episodes=2, heldout_episodes=1, epochs=1,
                                   env_kwargs={"horizon": 8}, progress=False, cache_dir=tmp_path / "cache")
    enc = load_vision_encoder(out)
    assert isinstance(enc, StereoPoseEncoder if design == "pose" else StereoAutoencoder)
    assert enc.features_dim == meta["features_dim"] == len(meta["feature_layout"])
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["design"] == design and record["data"]["n_train_frames"] == 18
    assert "ridge_probe" in record["heldout_errors"] and "planner_estimate" in record["reference_errors"]
    assert (tmp_path / "cache" / "rj45_train_s0_n2.npz").is_file()
    if design == "autoencoder":  # the decoder is not shipped
        assert not any(k.startswith("decoder") for k in torch.load(out, weights_only=True)["state_dict"])


def test_pretrain_encoders_cli_options(capsys):
    assert cli.main(["pretrain-encoders", "--env", RJ45_VISION, "--vision", "--action-noise", "0.3"]) == 2
    assert "--action-noise is only for the ft/proprio autoencoders" in capsys.readouterr().err
    assert cli.main(["pretrain-encoders", "--env", RJ45_VISION, "--design", "pose"]) == 2
    assert "--design is only for --vision" in capsys.readouterr().err
    assert cli.main(["pretrain-encoders", "--vision", "--env", "embodied_envs/Nope-v0"]) == 2
    assert "'embodied_envs/Nope-v0' is not an insertion id; the vision ids are" in capsys.readouterr().err
    assert cli.main(["pretrain-encoders", "--vision", "--env", RJ45_VISION, "--env-kwargs", "bogus:1"]) == 2
    assert "unknown keyword argument(s) ['bogus']" in capsys.readouterr().err


def test_residual_sac_trains_on_vision_features():
    from embodied_algos.residual_sac.residual_sac import ResidualSAC

    env = gym.make(RJ45_VISION, horizon=20)
    model = ResidualSAC("DrQPolicy", env, learning_starts=16, batch_size=8, buffer_size=200, seed=0, device="cpu",
                        policy_kwargs=dict(net_arch=[32, 32], features_extractor_kwargs=dict(
                            encoder_weights="rj45", freeze_encoders=True)))
    ext = model.policy.actor.features_extractor
    assert ext.stream_dims[FEATURES_KEY] == SHIPPED_FEATURES_DIM and ext.vision is None
    before = [p.clone() for p in model.policy.critic.qf0.parameters()]
    model.learn(40)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.critic.qf0.parameters(), strict=True))
    # the replay memory holds the features, no images
    assert model.replay_buffer.observations[FEATURES_KEY].shape[-1] == SHIPPED_FEATURES_DIM
    assert "stereo" not in model.replay_buffer.observations
    env.close()


def test_relative_pose_is_state_modes_pose():
    env = gym.make("embodied_envs/RJ45InsertionState-v0")
    try:
        obs, _ = env.reset(seed=2)
        obs, *_ = env.step(obs["plan_action"])
        np.testing.assert_array_equal(env.unwrapped.relative_pose("exact"), obs["pose"])
        assert np.abs(env.unwrapped.relative_pose("estimate") - obs["pose"])[:3].max() > 1e-5
        with pytest.raises(ValueError, match=r"source='truth' is not valid; allowed values: \['exact', 'estimate'\]"):
            env.unwrapped.relative_pose("truth")
    finally:
        env.close()
