import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gdpsr_env.gridworld import load_map
from gdpsr_env.gym_env import ENV_IDS, PomdpEnv
from gdpsr_env.worlds import WORLDS_DIR, load_world


@pytest.mark.parametrize("world", ["gw25", "tiger"])
def test_passes_gymnasium_env_checker(world):
    env = PomdpEnv(world)
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "states"),
    [
        ("gdpsr/GW25-v0", {}, 25),
        ("gdpsr/GW47-v0", {}, 47),
        ("gdpsr/Tiger-v0", {}, 2),
        ("gdpsr/World-v0", {"world": str(WORLDS_DIR / "psrtoolbox52.map")}, None),
        ("gdpsr/World-v0", {"world": str(WORLDS_DIR / "tiger.pomdp"), "max_steps": 7}, 2),
        ("gdpsr/GW25-v0", {"success_prob": 1.0, "max_steps": 20}, 25),
        ("gdpsr/World-v0", {"world": "random:3"}, None),
    ],
)
def test_registered_ids_pass_check_env_with_render_checks_and_no_warning(env_id, kwargs, states):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env speaks through warnings: none is allowed
        env = gym.make(env_id, render_mode="ansi", **kwargs)
        check_env(env.unwrapped)
    pomdp = env.unwrapped.pomdp
    if states is not None:
        assert pomdp.n_states == states
    if "max_steps" in kwargs:
        assert pomdp.max_steps == kwargs["max_steps"]
    env.close()


def test_registration_by_module_name_and_the_ids():
    assert set(ENV_IDS) == {"gdpsr/GW25-v0", "gdpsr/GW47-v0", "gdpsr/Tiger-v0",
                            "gdpsr/World-v0", "gdpsr/Ros-v0"}  # fmt: skip
    env = gym.make("gdpsr_env.gym_env:gdpsr/GW47-v0")
    assert env.unwrapped.pomdp.n_states == 47
    assert gym.spec("gdpsr/Ros-v0").nondeterministic
    with pytest.raises(ValueError, match="world is required"):
        gym.make("gdpsr/World-v0")
    with pytest.raises(ValueError, match="render_mode"):
        PomdpEnv("gw25", render_mode="human")


def test_ansi_draws_the_map_the_agent_and_the_goal():
    grid = load_map(WORLDS_DIR / "gw25.map")
    env = gym.make("gdpsr/GW25-v0", render_mode="ansi", success_prob=1.0)
    env.reset(seed=1)
    frame = env.render()
    lines = frame.splitlines()
    drawing, caption = lines[: grid.rows], lines[grid.rows]
    assert len(lines) == grid.rows + 1 and all(len(row) == grid.cols for row in drawing)
    assert "".join(drawing).count("A") == 1 and "".join(drawing).count("G") == 1
    r, c = next((r, c) for r, row in enumerate(drawing) for c, ch in enumerate(row) if ch == "A")
    assert (r, c) == grid.start and drawing[grid.goal[0]][grid.goal[1]] == "G"
    for rr in range(grid.rows):
        for cc in range(grid.cols):
            assert (drawing[rr][cc] == "#") == bool(grid.walls[rr, cc])
    assert caption.startswith("step 0")
    # A deterministic move: the agent is drawn where the true state is.
    _obs, _r, _term, _trunc, info = env.step(1)
    drawing = env.render().splitlines()[: grid.rows]
    row, col = grid.cells[info["state"]]
    assert drawing[row][col] == "A" and "action E" in env.render()
    tiger = gym.make("gdpsr/Tiger-v0", render_mode="ansi")
    tiger.reset(seed=0)
    assert len(tiger.render().splitlines()) == 1


def test_spaces_episode_and_info():
    pomdp = load_world("gw25")
    env = PomdpEnv(pomdp)
    assert env.action_space == gym.spaces.Discrete(4)
    assert env.observation_space == gym.spaces.Discrete(17)
    obs, info = env.reset(seed=3)
    assert obs == env.start_observation == 16
    assert info == {"state": int(np.argmax(pomdp.start)), "steps": 0}
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert 0 <= obs < 16 and info["steps"] == steps
        # the observation is the wall code of the true cell
        assert pomdp.Z[0, info["state"], obs] == 1.0
        if terminated or truncated:
            break
    assert terminated == bool(pomdp.terminal[info["state"]])
    assert reward == (1.0 if terminated else 0.0)
    assert truncated == (not terminated and steps == 11)
    with pytest.raises(ValueError):
        env.step(4)


def test_reset_seed_reproduces_episodes():
    env = PomdpEnv("gw47", max_steps=30)

    def run(seed):
        env.reset(seed=seed)
        out = []
        for t in range(30):
            obs, reward, terminated, truncated, info = env.step(t % 4)
            out.append((obs, info["state"]))
            if terminated or truncated:
                break
        return out

    assert run(5) == run(5)
    assert run(5) != run(6)
