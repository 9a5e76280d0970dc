"""The noise wrappers as Gymnasium's tools see them: check_env, the spec round trip, the
vector wrapper's spaces, noise, seeding and its relation to the robustness sweep's noise,
and one-line errors for bad arguments."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hypersnn_codegen.envs.noise import (KINDS, NoisyObservation, NoisyVectorObservation, add_noise, noise_rng,
                                         sample)
from hypersnn_codegen.envs.rollout import EpisodeGroup, make_vector_env, run_groups
from hypersnn_codegen.envs.tasks import TASKS
from hypersnn_codegen.errors import HypersnnError

# What check_env says of any correct wrapper with an unbounded space (the module's reason for
# one: noise has no bound); any other warning, e.g. the passive checker's "not within the
# observation space", fails the test.
EXPECTED_WARNINGS = ("is different from the unwrapped version", "minimum value is -infinity",
                     "maximum value is infinity")


@pytest.fixture(autouse=True)
def headless_pygame(monkeypatch):
    # check_env's render check opens each render mode, "human" included: no real window
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")


def scale_of(env_id):
    task = TASKS[env_id]
    return None if task.noise_scale is None else list(task.noise_scale)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "MountainCar-v0"])
def test_check_env_accepts_the_wrapper(env_id, kind):
    level = max(TASKS[env_id].noise_levels[kind])  # the task's strongest noise of this kind
    env = NoisyObservation(gym.make(env_id), kind, level, scale=scale_of(env_id), seed=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)]
    assert unexpected == []
    env.close()


def actions_for(env, n, seed=0):
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def episode(env, seed, actions):
    obs = [env.reset(seed=seed)[0]]
    for a in actions:
        o, _, term, trunc, _ = env.step(a)
        obs.append(o)
        if term or trunc:
            break
    return np.array(obs)


def test_spec_round_trip_recreates_the_wrapper():
    w = NoisyObservation(gym.make("Acrobot-v1"), "jitter", 0.5, scale=scale_of("Acrobot-v1"), seed=7)
    kwargs = {"kind": "jitter", "level": 0.5, "scale": tuple(scale_of("Acrobot-v1")), "seed": 7}
    assert w.spec.additional_wrappers[-1].kwargs == kwargs
    w.spec.to_json()  # the recorded arguments are JSON-friendly
    again = gym.make(w.spec)
    stack, e = [], again
    while isinstance(e, gym.Wrapper):
        stack.append(e)
        e = e.env
    rebuilt = [x for x in stack if isinstance(x, NoisyObservation)]
    assert len(rebuilt) == 1 and rebuilt[0]._saved_kwargs == kwargs
    actions = actions_for(w, 20)
    a, b = episode(w, 5, actions), episode(again, 5, actions)
    assert len(a) == 21 and np.array_equal(a, b)
    clean = episode(gym.make("Acrobot-v1"), 5, actions)
    assert not np.array_equal(a, clean)  # the rebuilt wrapper does add noise


def test_spec_round_trip_without_a_scale():
    w = NoisyObservation(gym.make("CartPole-v1"), "uniform", 0.1)
    assert w.spec.additional_wrappers[-1].kwargs == {"kind": "uniform", "level": 0.1, "scale": None, "seed": 0}
    actions = [0, 1] * 4
    assert np.array_equal(episode(w, 5, actions), episode(gym.make(w.spec), 5, actions))


@pytest.mark.parametrize("kind", KINDS)
def test_wrapper_noise_is_zero_at_level_zero_only(kind):
    actions = [0, 1] * 4
    clean = episode(gym.make("CartPole-v1"), 2, actions)
    quiet = episode(NoisyObservation(gym.make("CartPole-v1"), kind, 0.0), 2, actions)
    noisy = episode(NoisyObservation(gym.make("CartPole-v1"), kind, 0.05), 2, actions)
    assert np.array_equal(quiet, clean)
    assert (noisy != clean).mean() > 0.5  # not just one draw: most inputs of most steps
    assert noisy.dtype == np.float32


N_ENVS = 3


def vector_env(**kw):
    return gym.make_vec("CartPole-v1", num_envs=N_ENVS, vectorization_mode="sync", **kw)


def vector_run(env, seed, actions):
    obs = [env.reset(seed=seed)[0]]
    obs += [env.step(a)[0] for a in actions]
    return np.array(obs)


# Gymnasium 1.x has no check_env for vector environments (gymnasium.utils.env_checker takes
# a single gym.Env): the properties it would check are tested directly below.
def test_vector_wrapper_spaces_hold_every_observation():
    env = NoisyVectorObservation(vector_env(), "gaussian", 0.5, seed=3)
    assert env.single_observation_space == gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
    assert env.observation_space == gym.vector.utils.batch_space(env.single_observation_space, N_ENVS)
    assert env.observation_space.shape == (N_ENVS, 4)
    inner = vector_env().single_observation_space
    obs = vector_run(env, 0, actions_for(env, 60))  # long enough for terminations and autoresets
    assert all(o in env.observation_space for o in obs)
    assert not all(o in inner for row in obs for o in row)  # level 0.5 does leave CartPole's bounds


@pytest.mark.parametrize("kind", KINDS)
def test_vector_noise_is_sample_of_the_same_generator(kind):
    scale = [1.0, 0.5, 2.0, 0.25]
    actions = actions_for(vector_env(), 12)
    clean = vector_run(vector_env(), 11, actions)
    noisy = vector_run(NoisyVectorObservation(vector_env(), kind, 0.05, scale=scale), 11, actions)
    rng = noise_rng(11, kind, 0.05)
    expected = np.array([add_noise(o, sample(kind, rng, N_ENVS, 0.05, np.array(scale))) for o in clean])
    assert np.array_equal(noisy, expected)
    assert (noisy != clean).mean() > 0.5
    quiet = vector_run(NoisyVectorObservation(vector_env(), kind, 0.0, scale=scale), 11, actions)
    assert np.array_equal(quiet, clean)


def test_vector_wrapper_is_seeded_by_reset():
    env = NoisyVectorObservation(vector_env(), "uniform", 0.05, seed=0)
    actions = actions_for(env, 8)
    a, b = vector_run(env, 4, actions), vector_run(env, 4, actions)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, vector_run(env, 5, actions))
    # a list of seeds reseeds the noise from its first entry
    c = vector_run(env, [4, 5, 6], actions)
    rng = noise_rng(4, "uniform", 0.05)
    assert np.array_equal(c[0], add_noise(vector_env().reset(seed=[4, 5, 6])[0], sample("uniform", rng, N_ENVS, 0.05,
                                                                                         np.ones(4))))
    # without a seed the generator continues: the next draw of noise_rng(4, ...), not its first
    env.reset(seed=4)
    clean = vector_env()
    clean.reset(seed=4)
    rng = noise_rng(4, "uniform", 0.05)
    sample("uniform", rng, N_ENVS, 0.05, np.ones(4))  # the seeded reset's draw
    assert np.array_equal(env.reset()[0], add_noise(clean.reset()[0], sample("uniform", rng, N_ENVS, 0.05,
                                                                             np.ones(4))))


def test_vector_wrapper_sees_what_the_robustness_sweep_sees():
    # the sweep's perturbation, as evaluation/robustness.py's perturb_for builds it
    kind, level, seed, n, cap = "jitter", 0.08, 9, 4, 6
    scale = np.ones(4)

    def at_chunk(start):
        rng = noise_rng(seed, kind, level, start)
        return lambda obs: add_noise(obs, sample(kind, rng, obs.shape[0], level, scale))

    seen = []
    run_groups(lambda obs: np.zeros(len(obs), dtype=np.int64), "CartPole-v1", [EpisodeGroup(n, seed, at_chunk)],
               cap, on_step=lambda obs, a: seen.append(obs.copy()))
    env = NoisyVectorObservation(make_vector_env("CartPole-v1", n, cap), kind, level)
    mine = vector_run(env, seed, [np.zeros(n, dtype=np.int64)] * (len(seen) - 1))
    assert len(seen) == cap and np.array_equal(np.array(seen), mine)


def one_line_error(make):
    with pytest.raises(HypersnnError) as e:
        make()
    assert len(str(e.value).splitlines()) == 1
    return str(e.value)


BAD = [
    (dict(kind="pink"), "noise 'pink'"),
    (dict(level=-0.1), "noise level"),
    (dict(level=float("nan")), "noise level"),
    (dict(level=float("inf")), "noise level"),
    (dict(level="loud"), "noise level"),
    (dict(level=1e30, scale=[1e10] * 4), "float32's range"),
    (dict(scale=[1.0, 1.0]), "expected 4 finite numbers"),
    (dict(scale=[1.0, 1.0, float("nan"), 1.0]), "expected 4 finite numbers"),
    (dict(scale="wide"), "noise scale"),
    (dict(seed=-1), "noise seed"),
    (dict(seed=1.5), "noise seed"),
]


@pytest.mark.parametrize("bad,message", BAD)
def test_bad_arguments_are_one_line_errors(bad, message):
    args = dict(kind="gaussian", level=0.05, scale=None, seed=0) | bad
    assert message in one_line_error(lambda: NoisyObservation(gym.make("CartPole-v1"), **args))
    assert message in one_line_error(lambda: NoisyVectorObservation(vector_env(), **args))


def test_a_space_that_is_not_a_box_is_refused():
    message = one_line_error(lambda: NoisyObservation(gym.make("FrozenLake-v1"), "gaussian", 0.05))
    assert "needs a Box observation space" in message
