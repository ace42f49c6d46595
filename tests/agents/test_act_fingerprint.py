"""Fingerprints of every loop that steps an agent in a room: what each produces, bit for bit, on a tiny run.

Each caller (the training actors, the batched rollout and evaluation's batch-1 loop, evaluation's blocks, the
profiler's actor, the readout diagnostic) runs a few short episodes with fixed seeds; the test hashes (sha256) what
it returns and, through a spy on :meth:`agents.nets.LSTMAgent.act`, every step the agent took: the frames, previous
actions and rewards, first flags and state it was given, and the action, logits, values, state and embeddings it gave
back.  The constants were recorded from the code before the loops were merged into :mod:`agents.act`; a refactor of
the stepping must leave every one of them unchanged.

They pin this machine's float arithmetic as well (torch's CPU kernels on one thread, MuJoCo's renderer under
``MUJOCO_GL=egl``): a new torch or mujoco, or another CPU, may change them with no change to the loop.  Then record
them again from the commit before the change (``pytest tests/agents/test_act_fingerprint.py`` prints the new values
in its failure message) and check the refactor against those.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch

from agents.config import ProbeConfig
from agents.nets import LSTMAgent
from agents.probe import QAProbe
from agents.rollout import rollout
from agents.training.actors import ActorLoop, ActorSetup, RolloutSpec, allocate_buffers
from env.config import preset as env_preset
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv
from tests.agents.helpers import TINY_NET, EndsEarly

pytestmark = pytest.mark.usefixtures("one_thread")

FINGERPRINTS = {
    "actor_loop": "6f05a4d451f6663631cfb1d489618ec13778b8f3b517df32ba52a104f03f9706",
    "rollout_sampled_reader": "a3573ef350b8a85330504a1cc99fb768956724b40be82ab83010a0030dd14e5a",
    "rollout_greedy_ends_early": "daf08674fa5f69fa02aefd535398ae989b0ff55dc1dc1db6c0d1cb538049332b",
    "play_episode": "2932b9aac36f85a73dfea5be25a819a135782f58bd912ed6610e7458d1ddfd4d",
    "evaluate_block": "70a2015f9e41b55e283d921b4b462025f17972c5ae1aade4695bdd63f674af52",
    "profile_actor": "246680a7228fdf73678795675de7572341e380ae69cca87a9cf48a1a63bd6471",
    "readout_collect": "52854a9fc25193c0556507e16105ddff819f31eabd7521c109c46ee662d0a35d",
}
"""sha256 of each caller's output and agent steps, recorded before the refactor (see the module doc)."""


def _feed(h: Any, value: Any) -> None:
    """Hash ``value`` into ``h``: tensors and arrays by dtype, shape and bytes, containers item by item."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().contiguous().numpy()
    if isinstance(value, np.ndarray):
        h.update(f"array {value.dtype} {value.shape};".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        h.update(f"dict {len(value)};".encode())
        for key in sorted(value, key=str):
            _feed(h, str(key))
            _feed(h, value[key])
    elif isinstance(value, list | tuple):  # NamedTuples (CoreState, AgentStep) too
        h.update(f"{type(value).__name__} {len(value)};".encode())
        for item in value:
            _feed(h, item)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"{type(value).__name__};".encode())
        for field in dataclasses.fields(value):
            _feed(h, field.name)
            _feed(h, getattr(value, field.name))
    elif value is None or isinstance(value, bool | int | float | str | np.generic):
        h.update(f"{type(value).__name__} {value!r};".encode())
    else:
        raise TypeError(f"cannot fingerprint a {type(value).__name__}")


class Stream:
    """A running sha256 of every :meth:`LSTMAgent.act` call (inputs and outputs) and of what the caller returned."""

    def __init__(self) -> None:
        self.hash = hashlib.sha256()
        self.calls = 0

    def add(self, value: Any) -> None:
        _feed(self.hash, value)

    def hexdigest(self) -> str:
        return self.hash.hexdigest()


@pytest.fixture
def stream(monkeypatch: pytest.MonkeyPatch) -> Iterator[Stream]:
    """Spy on every agent step: its inputs and its :class:`~agents.nets.AgentStep` go into the stream's hash."""
    s = Stream()
    act = LSTMAgent.act

    def spy(self, obs_rgb, prev_action, prev_reward, first, state, sampler):
        s.add(("act", obs_rgb, prev_action, prev_reward, first, state, sampler.greedy))
        step = act(self, obs_rgb, prev_action, prev_reward, first, state, sampler)
        s.add(step)
        s.calls += 1
        return step

    monkeypatch.setattr(LSTMAgent, "act", spy)
    yield s


def check(name: str, s: Stream) -> None:
    assert s.calls > 0, "the agent never acted"
    got = s.hexdigest()
    assert got == FINGERPRINTS[name], f"fingerprint of {name} changed: {got}"


def tiny_model(seed: int = 0) -> LSTMAgent:
    torch.manual_seed(seed)
    return LSTMAgent(TINY_NET, 36, 48).eval()


class _Sink(list):
    def put(self, message: Any) -> None:
        self.append(message)


@pytest.fixture
def closing() -> Iterator[list]:
    """A list of envs (or loops) closed after the test."""
    made: list = []
    yield made
    for thing in made:
        thing.close()


def test_actor_loop(stream: Stream, closing: list) -> None:
    """Three unrolls of 5 steps of 2 rooms with 7-step episodes: auto-resets, questions, extra questions, seen."""
    model = tiny_model()
    env_cfg = env_preset("cpu", episode_steps=7, track_visibility=True)
    spec = RolloutSpec(5, 36, 48, TINY_NET.lstm_layers, TINY_NET.lstm_size, extra_questions=3, question_seen=True)
    setup = ActorSetup(env_cfg, questions=True, num_envs=2, unroll_length=5, seed=(3,), extra_questions=3)
    stats = _Sink()
    loop = ActorLoop(0, setup, model, stats)
    closing.append(loop)
    buffers = allocate_buffers(spec, 4, shared=False)

    class Never:
        def is_set(self) -> bool:
            return False

    for idx in ([0, 1], [2, 3], [1, 0]):
        assert loop.unroll(buffers, torch.tensor(idx), 5, Never())
        stream.add(buffers)
    stream.add(stats)
    assert len(stats) >= 2  # episodes ended inside the unrolls
    check("actor_loop", stream)


def _question_rooms(n: int, closing: list, **overrides: Any) -> list[QuestionWrapper]:
    rooms = [RoomEnv(env_preset("cpu", episode_steps=6, **overrides)) for _ in range(n)]
    closing.extend(rooms)
    return [QuestionWrapper(room) for room in rooms]


def test_rollout_sampled_with_reader(stream: Stream, closing: list) -> None:
    """Two chunks (2 rooms, then 1) of sampled episodes, states recorded at chosen steps, a reader network."""
    envs = _question_rooms(2, closing, track_visibility=True)
    done = rollout(
        tiny_model(0),
        envs,
        [5, 6, 7],
        options={"level": "color"},
        generator=torch.Generator().manual_seed(1),
        record_steps=(0, 2, 5),
        reader=tiny_model(1),
    )
    stream.add(pinned(done))
    check("rollout_sampled_reader", stream)


#: Rollout fields added after the fingerprints were recorded (tests/agents/test_rollout_memory.py checks them).
ADDED_LATER = ("since_in_view", "reader_h", "reader_c")


def pinned(done: Any) -> dict:
    """The rollout's fields as they were when its fingerprint was recorded."""
    return {k: v for k, v in dataclasses.asdict(done).items() if k not in ADDED_LATER}


def test_rollout_greedy_episodes_ending_apart(stream: Stream, closing: list) -> None:
    """Greedy episodes of 3, 4 and 5 steps in one chunk of 3 rooms and one of 1: rooms drop out of the batch."""
    rooms = [RoomEnv(env_preset("cpu", episode_steps=6)) for _ in range(3)]
    closing.extend(rooms)
    done = rollout(tiny_model(0), [EndsEarly(r) for r in rooms], [9, 10, 11, 12], greedy=True, record_steps=(1, 3))
    assert sorted(done.lengths.tolist()) == [3, 3, 4, 5]
    stream.add(pinned(done))
    check("rollout_greedy_ends_early", stream)


def _loaded_agent(model: LSTMAgent) -> Any:
    from agents.loading import LoadedAgent

    torch.manual_seed(2)
    probe = QAProbe(replace(ProbeConfig(), decoder_hidden=TINY_NET.lstm_size, decoder_layers=TINY_NET.lstm_layers))
    return LoadedAgent(model, env_preset("cpu", episode_steps=6), None, probe.eval())  # type: ignore[arg-type]


def test_play_episode(stream: Stream, closing: list) -> None:
    """Evaluation's batch-1 reference loop, sampled and greedy."""
    from agents.probing.evaluate import play_episode

    agent = _loaded_agent(tiny_model())
    (env,) = _question_rooms(1, closing)
    policy = torch.Generator().manual_seed(4)
    outcomes = [play_episode(agent, env, s, "shape", policy) for s in (20, 21)]
    outcomes += [play_episode(agent, env, s, "color", None) for s in (22,)]
    stream.add(outcomes)
    check("play_episode", stream)


def test_evaluate_block(stream: Stream, closing: list) -> None:
    """One evaluation block: the probe's answers on the rollout's final states and the seen-object flags."""
    from tqdm import tqdm

    from agents.probing.evaluate import _policy_generator, _run_block, eval_seeds

    agent = _loaded_agent(tiny_model())
    envs = _question_rooms(2, closing, track_visibility=True)
    with tqdm(total=3, disable=True) as bar:
        # the right/wrong and seen flags it returned when the fingerprint was recorded (logits and answers came later)
        outcomes, seen, *_ = _run_block(agent, envs, "color", eval_seeds(0, 1, 3), _policy_generator(0, 1, False), bar)
    stream.add((outcomes, seen))
    check("evaluate_block", stream)


def test_profile_actor(stream: Stream, monkeypatch: pytest.MonkeyPatch) -> None:
    """The profiler's actor: 2 rooms of 5-step episodes for 12 lock-steps, reset with seeds from its generator."""
    from lab.benchmarks import profile

    monkeypatch.setattr(profile, "env_preset", lambda name: env_preset(name, episode_steps=5))
    torch.manual_seed(0)
    result = profile.profile_actor("lstm", "cpu", steps=12, batch_size=2)
    assert result["envs"] == 2.0
    check("profile_actor", stream)


def test_readout_collect(stream: Stream) -> None:
    """The readout diagnostic's episodes: per-frame embeddings, states and colour targets, per-episode ones."""
    from lab.diagnostics.readout import ReadoutConfig, collect

    cfg = ReadoutConfig(episodes=6, batch=2, frame_stride=3, lags=(0, 2, 5), seed=3)
    out = collect(tiny_model(), env_preset("cpu", episode_steps=12), [31, 32, 33], cfg, "fingerprint")
    stream.add(out)
    check("readout_collect", stream)
