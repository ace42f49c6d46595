import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

import env  # noqa: E402,F401
from env.config import EnvConfig, preset  # noqa: E402
from env.room_env import RoomEnv  # noqa: E402


@pytest.fixture
def make_env():
    """A factory of RoomEnvs that closes them after the test."""
    made: list[RoomEnv] = []

    def factory(cfg: EnvConfig | None = None, **overrides) -> RoomEnv:
        e = RoomEnv(cfg or preset("cpu", **overrides))
        made.append(e)
        return e

    yield factory
    for e in made:
        e.close()


@pytest.fixture
def one_thread():
    """Tiny tensors: one torch thread avoids OpenMP spinning against whatever else shares the 2 cores.

    Modules of small-tensor tests use it for every test with ``pytestmark = pytest.mark.usefixtures("one_thread")``.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
