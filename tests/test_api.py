"""The Python API under the command line: train, evaluate, load a policy from a run folder."""

from __future__ import annotations

import json

import pytest

import embodied_algos as ea
from embodied_algos import api
from embodied_algos.errors import UsageError

#: a tiny EDPF-BDR run (two robots, 12-step episodes): seconds on one core
TINY = dict(num_envs=4, rollout_len=8, n_epochs=1, minibatch_size=16, diversity_batch=8, lstm_hidden=16,
            feature_dim=16, shared_hidden=32, critic_hidden=32)  # fmt: skip
DECK = {"num_agents": 2, "max_cycles": 12, "request_window": (4, 8), "request_lead": (0, 2)}


def test_train_evaluate_and_load_a_deck_run_from_python(tmp_path):
    run = ea.train("edpf_bdr", n_timesteps=64, seed=2, log_folder=tmp_path, env_kwargs=DECK,
                   hyperparams=TINY, progress=False)  # fmt: skip
    assert run == tmp_path / "edpf_bdr" / "DeckSwarm-v0_1" and (run / "checkpoint.pt").is_file()
    assert api.train("edpf_bdr", n_timesteps=32, log_folder=tmp_path, env_kwargs=DECK, hyperparams=TINY,
                     progress=False).name == "DeckSwarm-v0_2"  # the next free number  # fmt: skip
    info = api.run_info(run)
    assert (info.algo, info.env_id, info.seed, info.is_deck) == ("edpf_bdr", "embodied_envs/DeckSwarm-v0", 2, True)
    # the YAML's deck (layout) under the given kwargs, and the config's frame stack
    assert info.env_kwargs == {**DECK, "layout": "carrier", "request_window": [4, 8], "request_lead": [0, 2],
                               "frame_stack": 4}
    assert api.last_progress(run)["frames"] == "64"

    result = ea.evaluate(run, n_episodes=3, seed=5)
    assert result["algo"] == "edpf_bdr" and result["n_episodes"] == 3 and result["seed"] == 5
    assert json.loads((run / "eval.json").read_text())["metrics"] == json.loads(json.dumps(result["metrics"]))
    assert api.evaluate(run, n_episodes=2, out=False)["n_episodes"] == 2
    assert json.loads((run / "eval.json").read_text())["n_episodes"] == 3  # out=False wrote nothing
    assert len(api.summary_lines(result)) == 3

    policy = ea.load_policy(run)
    from embodied_envs.deck import DeckSwarmTorchEnv

    env = DeckSwarmTorchEnv(num_envs=2, seed=0, **{**DECK, "frame_stack": 4})
    assert policy(env.reset()).shape == (2, 2)
    with pytest.raises(UsageError, match="is a run of 'edpf_bdr', not 'mappo'"):
        api.evaluate(run, algo="mappo")
    with pytest.raises(UsageError, match="env_kwargs .* are for insertion runs"):
        api.evaluate(run, env_kwargs={"disturbance": "sway"})
    # resume continues the run to the new budget, with its own seed
    assert api.train("edpf_bdr", n_timesteps=96, resume=run, progress=False) == run
    assert api.last_progress(run)["frames"] == "96"
    with pytest.raises(UsageError, match="trained with seed 2; got seed 3"):
        api.train("edpf_bdr", n_timesteps=128, resume=run, seed=3, progress=False)
    with pytest.raises(UsageError, match="hyperparams would be ignored"):
        api.train("edpf_bdr", resume=run, hyperparams={"D_target": 1.0})


@pytest.mark.parametrize(("call", "message"), [
    (lambda: api.train("edpf_bdr", n_timesteps=-5), r"n_timesteps must be a positive integer .* got -5"),
    (lambda: api.train("edpf_bdr", n_timesteps=0), "got 0"),
    (lambda: api.train("mappo", env="embodied_envs/RJ45InsertionState-v0"), "is a deck algorithm"),
    (lambda: api.train("edpf_bdr", zoo_args=["--eval-freq", "5"]), "are rl_zoo3 flags"),
    (lambda: api.train("mappo", resume="somewhere"), "resume is only supported for algo 'edpf_bdr'"),
    (lambda: api.train("residual_sac", "embodied_envs/RJ45InsertionState-v0", zoo_args=["--seed", "1"]),
     r"zoo_args \['--seed'\]: these are set by the arguments seed"),
    (lambda: api.evaluate(algo="planner"), "needs env"),
    (lambda: api.evaluate(None, algo="sac"), "needs a run folder"),
    (lambda: api.evaluate("no/such/run"), "does not exist"),
])  # fmt: skip
def test_bad_calls_are_usage_errors_naming_the_input(call, message):
    with pytest.raises((UsageError, FileNotFoundError), match=message):
        call()


def test_a_folder_that_is_no_run_says_so(tmp_path):
    with pytest.raises(UsageError, match="is not a run folder"):
        api.run_info(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(UsageError, match="is not readable JSON"):
        api.run_info(tmp_path)
