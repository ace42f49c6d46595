"""The room as a ``gymnasium.Env``: 96x72 egocentric RGB, the 26 actions, the exploration reward.

Observations hold only what the agent may see (``{"rgb": (H, W, 3) uint8}``).
Privileged information -- the objects, the agent's pose, visits, per-object
visible pixels -- goes in ``info`` for probes, evaluation and the web app, and the
top-down map is rendered on request (:meth:`RoomEnv.render_map`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from env.actions import NUM_ACTIONS, action_spec
from env.config import EnvConfig
from env.mapview import draw_map
from env.physics import RoomPhysics
from env.render import RoomRenderer
from env.scene import (
    ObjectSpec,
    Scene,
    check_capacity,
    place_objects,
    sample_scene,
    validate_object,
    validate_scene,
)
from env.task import ExplorationTask


class RoomEnv(gym.Env):
    """The paper's L-shaped room with procedurally placed objects.

    ``reset`` options: ``constraint`` (a predicate over the list of objects; the scene
    is redrawn until it holds), ``num_objects`` (an exact count), ``objects`` (a list
    of :class:`~env.scene.ObjectSpec` to use as given) or ``scene`` (a full
    :class:`~env.scene.Scene`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None) -> None:
        self.cfg = config or EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        check_capacity(self.cfg)
        self.physics = RoomPhysics(self.cfg)
        side = max(self.cfg.width, self.cfg.height, self.cfg.map_size)
        self.renderer = RoomRenderer(self.physics.model, side, side)
        self.task = ExplorationTask()
        h, w = self.cfg.height, self.cfg.width
        self.observation_space = gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8)})
        self.action_space = gym.spaces.Discrete(NUM_ACTIONS)
        self.scene: Scene | None = None
        self.steps = 0
        self.trajectory: list[tuple[float, float]] = []
        self._frame: np.ndarray | None = None
        self._visible: np.ndarray | None = None  # the last segmentation's per-object pixels (visibility_every > 1)

    # ----------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"constraint", "num_objects", "objects", "scene"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: constraint, num_objects, objects, scene")
        constraint, num = options.get("constraint"), options.get("num_objects")
        if constraint is not None and not callable(constraint):
            raise ValueError(f"reset option 'constraint' must be a callable on the list of objects, got {constraint!r}")
        if num is not None and (not isinstance(num, int | np.integer) or isinstance(num, bool)):
            raise ValueError(f"reset option 'num_objects' must be an integer, got {num!r}")
        if "scene" in options:
            scene = options["scene"]
            if not isinstance(scene, Scene):
                raise ValueError(f"reset option 'scene' must be an env.scene.Scene, got {type(scene).__name__}")
            for o in scene.objects:
                validate_object(o)
            validate_scene(self.cfg, scene.objects, scene.agent_position)
        elif "objects" in options:
            objects = list(options["objects"])
            bad = [o for o in objects if not isinstance(o, ObjectSpec)]
            if bad:
                raise ValueError(f"reset option 'objects' must hold env.scene.ObjectSpec, got {bad[0]!r}")
            scene = place_objects(self.np_random, self.cfg, objects)
        else:
            scene = sample_scene(self.np_random, self.cfg, constraint, None if num is None else int(num))
        self.scene = scene
        self.physics.set_scene(scene)
        self.task.reset(self.physics)
        self.steps = 0
        self._visible = None
        self.trajectory = [tuple(self.physics.position)]
        obs = self._observe()
        return obs, self._info(reward=0.0)

    def step(self, action):
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        spec = action_spec(action)
        reward = 0.0
        for _ in range(self.cfg.action_repeat):
            self.physics.apply(spec)
            self.physics.sync()
            reward += self.task.reward(self.physics)
        self.steps += 1
        self.trajectory.append(tuple(self.physics.position))
        obs = self._observe()
        truncated = self.steps >= self.cfg.episode_steps
        return obs, reward, False, truncated, self._info(reward)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self._frame.copy() if self._frame is not None else None
        return None

    def close(self) -> None:
        self.renderer.close()

    # ----------------------------------------------------------------- privileged views
    def render_map(self, trajectory: bool = True) -> np.ndarray:
        """Top-down map (map_size, map_size, 3) with the agent's position, heading and path."""
        img = self.renderer.top_down(self.physics.data, self.physics.map_camera, self.cfg.map_size)
        path = self.trajectory if trajectory else self.trajectory[-1:]
        return draw_map(img, self.cfg, path, self.physics.yaw)

    def segmentation(self) -> np.ndarray:
        """Geom id of every egocentric pixel (H, W) int32, -1 for none."""
        return self.renderer.segmentation(self.physics.data, self.physics.ego_camera, self.cfg.width, self.cfg.height)

    def _observe(self) -> dict[str, np.ndarray]:
        self._frame = self.renderer.rgb(self.physics.data, self.physics.ego_camera, self.cfg.width, self.cfg.height)
        return {"rgb": self._frame}

    def _info(self, reward: float) -> dict[str, Any]:
        p = self.physics
        n = len(p.objects)
        info = {
            "objects": list(p.objects),
            "num_objects": n,
            "agent_position": p.position.copy(),
            "agent_yaw": p.yaw,
            "agent_pitch": p.pitch,
            "held": -1 if p.held is None else p.held.slot,
            "object_poses": p.object_poses(),
            "visiting": _padded(self.task.previous, self.cfg.max_objects),
            "rewarded": _padded(self.task.rewarded, self.cfg.max_objects),
            "visits": self.task.visits,
            "rounds": self.task.rounds,
        }
        if self.cfg.track_visibility:
            if self._visible is None or self.steps % self.cfg.visibility_every == 0:
                self._visible = _padded(p.visible_pixels(self.segmentation()), self.cfg.max_objects)
            info["visible_pixels"] = self._visible.copy()
        return info


def _padded(values: np.ndarray, length: int) -> np.ndarray:
    """Per-object values padded to ``max_objects`` entries, so that vector envs can stack them."""
    out = np.zeros(length, values.dtype)
    out[: len(values)] = values
    return out
