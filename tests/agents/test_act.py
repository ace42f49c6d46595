"""The one agent-and-room step loop (agents.act): its three episode ends, its hooks and its guards."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.act import AgentStepper, Recorder, Transition
from agents.nets import ActionSampler, LSTMAgent
from env.config import preset as env_preset
from env.room_env import RoomEnv
from tests.agents.helpers import TINY_NET

pytestmark = pytest.mark.usefixtures("one_thread")


class EndsEarly(gym.Wrapper):
    """Terminates the episode after ``3 + seed % 3`` steps (the room itself truncates at 6)."""

    def reset(self, *, seed=None, options=None):
        self.limit, self.steps = 3 + int(seed or 0) % 3, 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        return obs, reward, terminated or self.steps >= self.limit, truncated, info


@pytest.fixture(scope="module")
def model() -> LSTMAgent:
    torch.manual_seed(0)
    return LSTMAgent(TINY_NET, 36, 48).eval()


@pytest.fixture
def rooms() -> Iterator:
    made: list[RoomEnv] = []

    def factory(n: int) -> list[gym.Env]:
        made.extend(RoomEnv(env_preset("cpu", episode_steps=6)) for _ in range(n))
        return [EndsEarly(room) for room in made[-n:]]

    yield factory
    for room in made:
        room.close()


class Log(Recorder):
    """Every hook call: ("acted", t, rows) and ("stepped", t, rows, [done...])."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def acted(self, stepper: AgentStepper) -> None:
        assert stepper.out is not None and len(stepper.out.action) == len(stepper.rows) == len(stepper.obs)
        self.calls.append(("acted", stepper.t, stepper.rows.tolist()))

    def stepped(self, stepper: AgentStepper, transitions) -> None:
        assert [tr.env for tr in transitions] == stepper.rows.tolist()
        self.calls.append(("stepped", stepper.t, stepper.rows.tolist(), [tr.done for tr in transitions]))


def greedy() -> ActionSampler:
    return ActionSampler(greedy=True)


def test_drop_plays_each_room_to_its_end_and_the_batch_shrinks(model: LSTMAgent, rooms) -> None:
    log = Log()
    stepper = AgentStepper(model, rooms(3), greedy(), recorders=[log])
    stepper.run([0, 1, 2])  # episodes of 3, 4 and 5 steps
    assert stepper.episode_length.tolist() == [3, 4, 5] and not stepper.running and stepper.rows.size == 0
    acted = [(t, rows) for name, t, rows, *_ in log.calls if name == "acted"]
    assert acted == [(0, [0, 1, 2]), (1, [0, 1, 2]), (2, [0, 1, 2]), (3, [1, 2]), (4, [2])]
    ends = [(t, done) for name, t, rows, *rest in log.calls if name == "stepped" for done in rest]
    assert ends[2] == (2, [True, False, False]) and ends[-1] == (4, [True])


def test_a_dropped_room_leaves_the_others_as_if_alone(model: LSTMAgent, rooms) -> None:
    finals = {}

    class Finals(Recorder):
        def stepped(self, stepper: AgentStepper, transitions) -> None:
            for j, tr in enumerate(transitions):
                if tr.done:
                    finals[tr.env] = stepper.out.state.h[:, j].clone()

    AgentStepper(model, rooms(2), greedy(), recorders=[Finals()]).run([0, 1])  # room 0 leaves after 3 steps
    alone = AgentStepper(model, rooms(1), greedy())
    alone.reset([1])
    alone.act()
    while True:
        h = alone.out.state.h[:, 0].clone()
        if alone.step_rooms()[0].done:
            break
        alone.act()
    assert torch.allclose(finals[1], h, atol=1e-6)


def test_reset_starts_a_new_episode_at_once_with_first_set(model: LSTMAgent, rooms) -> None:
    seeds = iter(range(100, 200))
    stepper = AgentStepper(model, rooms(2), greedy(), on_end="reset", reset_seed=lambda i: next(seeds))
    stepper.reset([0, 1])
    stepper.act()
    ended: list[Transition] = []
    firsts = []
    for _ in range(8):
        ended += [tr for tr in stepper.step() if tr.done]
        firsts.append(stepper.first.tolist())
        assert stepper.running and stepper.rows.tolist() == [0, 1]
    assert [(tr.env, tr.episode_length) for tr in ended[:2]] == [(0, 3), (1, 4)]
    assert firsts[2] == [True, False] and firsts[3] == [False, True]  # the new episodes' first frames
    assert stepper.t == 8
    with pytest.raises(ValueError, match="never end"):
        stepper.run([0, 1])


def test_stop_consumes_the_final_frame_then_refuses_to_step(model: LSTMAgent, rooms) -> None:
    stepper = AgentStepper(model, rooms(1), greedy(), on_end="stop")
    stepper.reset([0])
    stepper.act()
    transitions = [stepper.step()[0] for _ in range(3)]
    assert [tr.done for tr in transitions] == [False, False, True]
    assert stepper.out is not None and not stepper.first.any() and not stepper.running  # the final frame's step
    assert stepper.rows.tolist() == [0] and stepper.prev_reward.tolist() == [transitions[-1].reward]
    with pytest.raises(RuntimeError, match="reset"):
        stepper.step_rooms()
    stepper.reset([0])  # the same room again: the same episode
    stepper.act()
    again = [stepper.step()[0] for _ in range(3)]
    assert [tr.episode_return for tr in again] == [tr.episode_return for tr in transitions]


def test_guards(model: LSTMAgent, rooms) -> None:
    with pytest.raises(ValueError, match="on_end"):
        AgentStepper(model, rooms(1), greedy(), on_end="loop")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least one room"):
        AgentStepper(model, [], greedy())
    stepper = AgentStepper(model, rooms(2), greedy())
    with pytest.raises(RuntimeError, match="reset"):
        stepper.act()
    with pytest.raises(ValueError, match="2 rooms"):
        stepper.reset([0])
    stepper.reset([0, 1])
    with pytest.raises(RuntimeError, match="act"):
        stepper.step_rooms()
    stepper.act()
    with pytest.raises(RuntimeError, match="step_rooms"):
        stepper.act()
    assert stepper.action.shape == (2,) and np.array_equal(stepper.rows, [0, 1])


def test_only_the_stepper_calls_the_agent_step_in_the_library_and_the_lab() -> None:
    """``LSTMAgent.act(frames, action, reward, first, state, sampler)`` is called from agents/act.py alone: the
    training actors, evaluation, the post-hoc collection, the diagnostics, profiling and the web app's session all
    step through :class:`agents.act.AgentStepper`."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    callers = set()
    for folder in ("agents", "lab", "app", "env"):
        for path in (root / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "act":
                    if len(node.args) + len(node.keywords) == 6:
                        callers.add(path.relative_to(root).as_posix())
    assert callers == {"agents/act.py"}


def test_given_actions_replace_the_sampled_ones_and_the_agent_consumes_them(model: LSTMAgent, rooms) -> None:
    """A person driving: the rooms take the given actions, which become the agent's previous actions, and the
    agent's inputs and state then differ from those of its own actions exactly as that action's consequences."""
    own, driven = (AgentStepper(model, rooms(2), greedy()) for _ in range(2))
    for stepper in (own, driven):
        stepper.reset([0, 1])
        stepper.act()
    sampled = own.action.clone()
    chosen = [(int(a) + 1) % 26 for a in sampled]  # never the policy's own pick
    own.step(sampled)  # the policy's own actions, given explicitly: as if none were given
    driven.step(chosen)
    assert driven.prev_action.tolist() == chosen and own.prev_action.tolist() == sampled.tolist()
    replay = AgentStepper(model, rooms(2), greedy())
    replay.reset([0, 1])
    replay.act()
    replay.step()
    assert torch.equal(replay.rgb, own.rgb) and torch.equal(replay.out.state.h, own.out.state.h)
    assert not torch.equal(driven.rgb, own.rgb)  # the rooms moved otherwise
    with pytest.raises(ValueError, match="1 actions for 2 rooms"):
        driven.step([0])
    with pytest.raises(ValueError, match=r"actions must be in 0\.\.25"):
        driven.step([0, 26])
