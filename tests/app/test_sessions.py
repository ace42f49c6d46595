"""The session's parts on their own: playback's commands and clock, the features someone wants, the stepper."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.sessions.control import FeatureWants, Playback
from app.settings import ServerSettings


def _playback(**kwargs) -> Playback:
    return Playback(ServerSettings(start_playing=False, **kwargs))


def test_step_and_play_on_a_finished_episode_draw_the_next_room():
    p = _playback()
    p.control("step", None, None)
    assert p.next_command() == "step"
    p.applied()
    p.published(done=True)
    p.control("step", None, None)
    p.control("play", 20.0, None)
    assert [p.next_command(), p.next_command()] == ["new_room", "new_room"]
    assert p.playing_and_speed(done=True) == (False, 20.0) and p.playing_and_speed(done=False) == (True, 20.0)


def test_playing_ticks_and_pause_or_stop_end_the_ticks():
    p = _playback(steps_per_second=50.0)
    p.control("play", None, None)
    p.ticks_from_now()
    assert p.next_command() == "tick"
    p.control("pause", None, None)
    got = []
    waiter = threading.Thread(target=lambda: got.append(p.next_command()))
    waiter.start()
    waiter.join(0.1)
    assert waiter.is_alive()  # paused: it waits
    p.stop()
    waiter.join(2)
    assert got == [None] and p.stopped


def test_a_finished_playing_episode_rolls_on_after_the_pause():
    p = _playback(auto_next_pause_seconds=0.05)
    p.control("play", None, None)
    p.published(done=True)
    assert p.next_episode_in(done=True) is None  # not finished by a step yet
    p.episode_ended()
    assert 0 <= p.next_episode_in(done=True) <= 0.05
    assert p.next_command() == "new_room"
    p.control(None, None, False)
    p.episode_begins()
    assert p.next_episode_in(done=True) is None and not p.auto_next


def test_wait_idle_waits_for_the_command_being_applied():
    p = _playback()
    p.queue("question")
    assert not p.wait_idle(lambda: True, timeout=0.01)
    assert p.next_command() == "question"
    assert not p.wait_idle(lambda: True, timeout=0.01)  # being applied
    p.applied()
    assert p.wait_idle(lambda: True, timeout=0.01)


def test_features_are_wanted_by_clients_or_for_a_while_and_checked():
    wants = FeatureWants()
    assert not wants.wants("hd")
    wants.want("hd")
    wants.want("hd", False)
    wants.want("hd", False)  # never below none
    assert not wants.wants("hd")
    wants.keep("knowledge")
    assert wants.wants("knowledge") and not wants.wants("hd")
    with pytest.raises(ValueError, match="unknown feature 'map'"):
        wants.want("map")


def test_the_stepper_replays_an_episode_from_its_seed():
    from app.agent import load_inspected_agent
    from app.sessions.stepping import EpisodeStepper

    agent = load_inspected_agent(ServerSettings(seed=0))

    def episode(stepper: EpisodeStepper) -> tuple:
        start = stepper.reset(5, "color")
        steps = [stepper.step() for _ in range(6)]
        return start, steps, stepper.rgb.copy(), stepper.state.h.clone().numpy(), stepper.episode_return

    stepper = EpisodeStepper(agent)
    try:
        first, again = episode(stepper), episode(stepper)
    finally:
        stepper.close()
    assert first[0] == again[0] and first[0].level == "color" and len(first[0].objects) > 0
    assert first[1] == again[1] and np.array_equal(first[2], again[2]) and np.array_equal(first[3], again[3])
    assert first[4] == again[4] == sum(s.reward for s in first[1])
