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
