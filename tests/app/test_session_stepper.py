"""A session steps its agent as :class:`agents.act.AgentStepper` does with ``on_end="stop"``, bit for bit.

The session thread (``app.sessions.Session``) still has its own copy of the step loop; this pins that it and the
stepper, driven as a session drives it (one stepper per episode, sampler seeded with the episode's room seed; reset
and act to begin, ``step()`` per command), give the same snapshots: the frame, the agent's state, the reward, the
return and ``done``, through an episode's end, a ``step`` after it (a new room), a ``restart`` and a ``new_room``.
When the session moves onto the stepper this test must still pass.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from agents.act import AgentStepper
from agents.nets import ActionSampler
from app.agent import untrained_agent
from app.sessions import Session
from app.settings import ServerSettings
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv

pytestmark = pytest.mark.usefixtures("one_thread")

COMMANDS = ["step"] * 6 + ["restart"] + ["step"] * 2 + ["new_room"] + ["step"] * 2
"""Five steps end the 5-step episode; a step after the end starts a new room; then that room again, then another."""


def test_session_snapshots_equal_the_stepper_driven_as_the_session_drives_it() -> None:
    agent = untrained_agent("lstm", "cpu", seed=0)
    agent = replace(agent, env_config=replace(agent.env_config, episode_steps=5))
    settings = ServerSettings(max_sessions=1, start_playing=False, auto_next=False, seed=0, idle_timeout_seconds=60)
    session = Session("s", agent, settings, seed=3, level="color")
    session.start()
    snaps = [session.snapshot()]
    try:
        for command in COMMANDS:
            session.control(command)
            assert session.wait_idle()
            snaps.append(session.snapshot())
    finally:
        session.close()
    assert [s.done for s in snaps].count(True) == 1 and [s.episode for s in snaps] == [0] * 6 + [1, 2, 2, 2, 3, 3, 3]

    env = QuestionWrapper(RoomEnv(agent.env_config), qcfg=agent.qcfg)
    try:

        def begin(seed: int) -> AgentStepper:  # what Session._begin_episode does with the room and the agent
            sampler = ActionSampler(generator=torch.Generator().manual_seed(seed))
            stepper = AgentStepper(agent.model, [env], sampler, on_end="stop")
            stepper.reset([seed], {"level": "color"})
            stepper.act()
            return stepper

        stepper, reward = begin(snaps[0].seed), 0.0
        for snap, command in zip(snaps, [None, *COMMANDS], strict=True):
            if command == "step" and stepper.running:
                reward = stepper.step()[0].reward
            elif command is not None:  # restart, new_room, or a step after the end; the snapshot has the seed
                stepper, reward = begin(snap.seed), 0.0
            assert stepper.out is not None
            assert (snap.step, snap.done) == (stepper.t, not stepper.running)
            assert (snap.reward, snap.episode_return) == (reward, float(stepper.episode_return[0]))
            assert torch.equal(torch.from_numpy(snap.rgb), torch.from_numpy(stepper.obs[0]["rgb"]))
            assert torch.equal(snap.state.h, stepper.out.state.h) and torch.equal(snap.state.c, stepper.out.state.c)
    finally:
        env.close()
