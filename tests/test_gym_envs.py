"""Tests of course_lib.envs.gym_envs: the gymnasium API, seeding, sampling, registration."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from course_lib import mdp
from course_lib.envs import frozen_lake, gridworld, gym_envs
from course_lib.envs.gridworld import RIGHT


def _rollout(env, actions, seed):
    """States, rewards and termination flags of one episode driven by a fixed action list."""
    s, _ = env.reset(seed=seed)
    states, rewards = [s], []
    for a in actions:
        s, r, terminated, truncated, _ = env.step(a)
        states.append(s)
        rewards.append(r)
        if terminated or truncated:
            break
    return states, rewards


def test_check_env_passes_without_warnings_for_registered_gridworld():
    """gymnasium's own env checker accepts GridWorldEnv (made through the registry)."""
    env = gymnasium.make(gym_envs.ENV_ID, height=4, width=5, slip=0.2, terminal=[(3, 4)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_check_env_passes_for_tabular_env(random_mdp, sparse):
    """A TabularEnv around a random MDP passes check_env (render checked separately)."""
    env = gym_envs.TabularEnv(random_mdp(6, 3, sparse=sparse, seed=4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)  # without a spec it cannot re-make the env
    assert env.observation_space.n == 6 and env.action_space.n == 3


def test_same_seed_same_trajectory_different_seed_different(random_mdp):
    """reset(seed=...) fixes the whole trajectory; another seed gives another one."""
    env = gym_envs.TabularEnv(random_mdp(8, 3, seed=1))
    actions = np.random.default_rng(0).integers(3, size=60)
    first, r1 = _rollout(env, actions, seed=5)
    second, r2 = _rollout(env, actions, seed=5)
    other, _ = _rollout(env, actions, seed=6)
    assert first == second and r1 == r2
    assert first != other


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_empirical_transitions_match_P(random_mdp, sparse):
    """Over a long random walk, the frequency of s' after (s, a) matches P[s, a, s'].

    Each of the 18 (s, a) pairs is visited 700-1,400 times; we allow 5 standard
    deviations sqrt(p (1 - p) / n) per entry and demand P = 0 entries never occur.
    """
    world = random_mdp(6, 3, sparse=sparse, seed=2)
    env = gym_envs.TabularEnv(world)
    P = world.dense_P()
    counts = np.zeros_like(P)
    rng = np.random.default_rng(1)
    s, _ = env.reset(seed=3)
    for a in rng.integers(3, size=20_000):
        s_next, r, terminated, truncated, info = env.step(a)
        assert r == world.R[s, a] and not terminated and not truncated
        assert info["prob"] == pytest.approx(P[s, a, s_next])
        counts[s, a, s_next] += 1
        s = s_next
    n = counts.sum(axis=2, keepdims=True)
    assert n.min() > 500  # every pair is visited often enough to test
    sigma = np.sqrt(P * (1 - P) / n)
    worst = np.abs(counts / n - P) - 5 * sigma
    assert worst.max() <= 1e-12, f"(s, a, s') = {np.unravel_index(worst.argmax(), P.shape)}"


def test_reset_samples_rho0(random_mdp):
    """Initial states over many resets follow rho0 (5-sigma per state)."""
    world = random_mdp(6, 2, seed=9)
    env = gym_envs.TabularEnv(world)
    starts = np.array([env.reset(seed=i)[0] for i in range(3000)])
    freq = np.bincount(starts, minlength=6) / starts.size
    sigma = np.sqrt(world.rho0 * (1 - world.rho0) / starts.size)
    assert np.all(np.abs(freq - world.rho0) <= 5 * sigma + 1e-12), (freq, world.rho0)


def test_terminated_on_entering_a_terminal_state_and_truncated_by_time_limit():
    """terminated comes exactly on the step into a terminal cell; TimeLimit truncates at 100."""
    rewards = np.zeros((1, 4))
    rewards[0, 3] = 1.0
    corridor = dict(height=1, width=4, rewards=rewards, terminal=[(0, 3)], start=(0, 0))
    env = gymnasium.make(gym_envs.ENV_ID, **corridor)
    env.reset(seed=0)
    steps = [env.step(RIGHT) for _ in range(3)]
    assert [step[0] for step in steps] == [1, 2, 3]
    assert [step[1] for step in steps] == [0.0, 0.0, 1.0]
    assert [step[2] for step in steps] == [False, False, True]
    assert env.spec.max_episode_steps == 100
    env = gymnasium.make(gym_envs.ENV_ID, height=2, width=2)
    env.reset(seed=0)
    flags = [env.step(0)[2:4] for _ in range(100)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_gym_make_with_module_prefix_registers_lazily():
    """In a fresh interpreter: `import course_lib` registers nothing; "module:id" imports and
    registers; plain ids then work; registering twice (a reload) warns nothing."""
    script = f"""
import importlib, warnings
import gymnasium, course_lib
assert {gym_envs.ENV_ID!r} not in gymnasium.registry, "import course_lib must not register"
env = gymnasium.make("course_lib.envs.gym_envs:{gym_envs.ENV_ID}", height=3, width=2)
assert env.unwrapped.world.shape == (3, 2) and env.spec.max_episode_steps == 100
assert gymnasium.make({gym_envs.ENV_ID!r}).unwrapped.world.shape == (5, 5)
import course_lib.envs.gym_envs as g
with warnings.catch_warnings():
    warnings.simplefilter("error")
    importlib.reload(g)
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_gridworld_env_kwargs_reach_make_gridworld():
    """GridWorldEnv builds exactly make_gridworld(**kwargs) and keeps it as .world."""
    kwargs = dict(walls=[(1, 1)], terminal=[(2, 2)], slip=0.3, gamma=0.8)
    env = gymnasium.make(gym_envs.ENV_ID, height=3, width=3, **kwargs).unwrapped
    reference = gridworld.make_gridworld(3, 3, **kwargs)
    np.testing.assert_array_equal(env.mdp.P, reference.mdp.P)
    np.testing.assert_array_equal(env.mdp.terminal, reference.mdp.terminal)
    assert env.mdp.gamma == 0.8


def test_frozen_lake_tabular_env_behaves_like_gymnasium():
    """Optimal policy on slippery 4x4: goal rate and mean episode length agree with gymnasium.

    With n = 1000 episodes per env, a success rate near 0.74 has a standard error
    of ~0.014 per env, ~0.02 for the difference; we allow 0.08 (4 sigma).
    Mean returns agree too: our reward R[s, a] is gymnasium's expected reward.
    """
    lake = frozen_lake.frozen_lake("4x4", gamma=0.99)
    _, pi = mdp.value_iteration(lake.mdp.P, lake.mdp.R, 0.99)
    policy = pi.argmax(axis=1)
    ours = gymnasium.wrappers.TimeLimit(gym_envs.TabularEnv(lake.mdp), max_episode_steps=100)
    theirs = gymnasium.make("FrozenLake-v1", map_name="4x4", is_slippery=True)
    stats = {}
    for name, env in (("ours", ours), ("gymnasium", theirs)):
        goals, lengths, returns = [], [], []
        for episode in range(1000):
            s, _ = env.reset(seed=episode)
            total, done, t = 0.0, False, 0
            while not done:
                s, r, terminated, truncated, _ = env.step(int(policy[s]))
                total, t, done = total + r, t + 1, terminated or truncated
            goals.append(s == 15)
            lengths.append(t)
            returns.append(total)
        stats[name] = np.mean(goals), np.mean(lengths), np.mean(returns)
    (g1, l1, r1), (g2, l2, r2) = stats["ours"], stats["gymnasium"]
    assert 0.6 < g2 < 0.85, "the reference itself looks wrong"
    assert abs(g1 - g2) < 0.08, f"goal rate {g1:.3f} vs gymnasium {g2:.3f}"
    assert abs(r1 - r2) < 0.08, f"mean return {r1:.3f} vs gymnasium {r2:.3f}"
    assert abs(l1 - l2) < 0.1 * l2, f"mean episode length {l1:.1f} vs gymnasium {l2:.1f}"


def test_ansi_render_marks_the_agent():
    """render() in 'ansi' mode draws the map with the agent's cell in brackets."""
    lake = frozen_lake.frozen_lake("4x4", is_slippery=False)
    env = gym_envs.TabularEnv(lake.mdp, shape=lake.shape, tiles=lake.desc, render_mode="ansi")
    env.reset(seed=0)
    assert env.render().splitlines()[0] == "[S] F  F  F "
    env.step(RIGHT)
    lines = env.render().splitlines()
    assert lines[0] == "(Right)" and lines[1] == " S [F] F  F " and lines[4] == " H  F  F  G "
    plain = gym_envs.TabularEnv(lake.mdp, render_mode="ansi")
    plain.reset(seed=0)
    assert plain.render() == "state 0\n"


def test_misuse_raises_clear_errors(random_mdp):
    """step before reset, invalid actions, unknown render modes and bad shapes are refused."""
    world = random_mdp(6, 3)
    env = gym_envs.TabularEnv(world)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an int in \[0, 3\)"):
        env.step(3)
    with pytest.raises(ValueError, match="render_mode"):
        gym_envs.TabularEnv(world, render_mode="human")
    with pytest.raises(ValueError, match="H \\* W = S = 6"):
        gym_envs.TabularEnv(world, shape=(2, 2))
    with pytest.raises(TypeError, match="TabularMDP"):
        gym_envs.TabularEnv(world.P)
