"""Explorer episodes for the diagnostics: rooms walked by the scripted explorer, frames and objects kept in memory."""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from env.config import EnvConfig
from env.explorer import RandomWalkExplorer
from env.questions.seen import SEEN_PIXELS
from env.room_env import RoomEnv
from env.scene import ObjectSpec


# ----------------------------------------------------------------------------- episodes
@dataclass
class Episodes:
    """Scripted-explorer episodes, every frame kept (N episodes of T frames)."""

    frames: np.ndarray
    """``[N, T, H, W, 3]`` uint8: the frames the agent consumes (frame t is seen before action t)."""
    prev_action: np.ndarray
    """``[N, T]`` int64: the action taken before frame t (0 at t = 0, where it is masked)."""
    prev_reward: np.ndarray
    """``[N, T]`` float32: the reward received before frame t."""
    objects: list[list[ObjectSpec]]
    """Each room's objects at its last frame."""
    seeds: list[int]
    """Each room's seed."""
    returns: np.ndarray
    """``[N]``: the explorer's exploration return."""
    seen_step: np.ndarray | None = None
    """``[N, max_objects]`` int64: the first frame t at which each object had ``SEEN_PIXELS`` visible pixels (``T``
    if never, and for empty slots), when collected with ``visibility``; else None."""
    pixels: np.ndarray | None = None
    """``[N, T, max_objects]`` int32: each object's visible pixels in frame t (0 for empty slots), when collected
    with ``visibility``; else None."""
    object_slots: np.ndarray | None = None
    """``[N, T, H, W]`` int8: which object (its slot) each pixel of frame t shows, -1 for the room (walls, floor,
    sky), when collected with ``object_maps``; else None.  Privileged (from the segmentation render)."""

    def first(self, n: int) -> Episodes:
        """The first ``n`` episodes (views, no copy)."""
        return Episodes(
            self.frames[:n],
            self.prev_action[:n],
            self.prev_reward[:n],
            self.objects[:n],
            self.seeds[:n],
            self.returns[:n],
            None if self.seen_step is None else self.seen_step[:n],
            None if self.pixels is None else self.pixels[:n],
            None if self.object_slots is None else self.object_slots[:n],
        )

    def object_mask(self, rows: np.ndarray) -> Tensor | None:
        """Episodes ``rows`` time first, whether each pixel shows an object: ``[T, B, H, W]`` bool (None without
        :attr:`object_slots`)."""
        if self.object_slots is None:
            return None
        return torch.from_numpy(self.object_slots[rows] >= 0).transpose(0, 1)


def collect_episodes(
    env_cfg: EnvConfig,
    seeds: Sequence[int],
    explorer_seed: int,
    desc: str = "collect",
    visibility: bool = False,
    object_maps: bool = False,
) -> Episodes:
    """Play one random-walk episode per seed and keep its frames, actions and rewards (and, with ``visibility``,
    the step at which each object was first seen: a segmentation render per frame; with ``object_maps``, which
    object each pixel shows)."""
    room = RoomEnv(env_cfg)
    n, steps = len(seeds), env_cfg.episode_steps
    frames = np.zeros((n, steps, env_cfg.height, env_cfg.width, 3), np.uint8)
    prev_action = np.zeros((n, steps), np.int64)
    prev_reward = np.zeros((n, steps), np.float32)
    returns = np.zeros(n)
    objects: list[list[ObjectSpec]] = []
    seen_step = np.full((n, env_cfg.max_objects), steps, np.int64) if visibility else None
    visible = np.zeros((n, steps, env_cfg.max_objects), np.int32) if visibility else None
    slots = np.full((n, steps, env_cfg.height, env_cfg.width), -1, np.int8) if object_maps else None
    try:
        for i, s in enumerate(tqdm(seeds, desc=desc, unit="episode", file=sys.stderr, dynamic_ncols=True)):
            walker = RandomWalkExplorer.for_room(np.random.default_rng([explorer_seed, int(s)]), env_cfg)
            obs, info = room.reset(seed=int(s))
            for t in range(steps):
                frames[i, t] = obs["rgb"]
                segmentation = room.segmentation() if visibility or object_maps else None
                if slots is not None and segmentation is not None:
                    slots[i, t] = np.where(segmentation >= 0, room.physics.geom_slot[segmentation], -1)
                if seen_step is not None and visible is not None:
                    pixels = room.physics.visible_pixels(segmentation)
                    visible[i, t, : len(pixels)] = pixels
                    newly = (pixels >= SEEN_PIXELS) & (seen_step[i, : len(pixels)] == steps)
                    seen_step[i, : len(pixels)][newly] = t
                action = walker.act(room.physics.position)
                obs, reward, terminated, truncated, step_info = room.step(action)
                returns[i] += reward
                if t + 1 < steps:
                    prev_action[i, t + 1], prev_reward[i, t + 1] = action, reward
                info = step_info if not (terminated or truncated) else info
                if terminated or truncated:
                    break
            objects.append(list(info["objects"]))
    finally:
        room.close()
    return Episodes(
        frames, prev_action, prev_reward, objects, [int(s) for s in seeds], returns, seen_step, visible, slots
    )


def time_major(episodes: Episodes, rows: np.ndarray) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Episodes ``rows`` as the agent's unroll, time first: frames ``[T, B, H, W, 3]``, previous action and
    reward, ``notdone`` (False at t = 0 only), and the action taken after each frame (the last one, which
    has no next frame, is 0)."""
    frames = torch.from_numpy(episodes.frames[rows]).transpose(0, 1)
    prev_action = torch.from_numpy(episodes.prev_action[rows]).transpose(0, 1)
    prev_reward = torch.from_numpy(episodes.prev_reward[rows]).transpose(0, 1)
    notdone = torch.ones(prev_action.shape, dtype=torch.bool)
    notdone[0] = False
    actions = torch.zeros_like(prev_action)
    actions[:-1] = prev_action[1:]
    return frames, prev_action, prev_reward, notdone, actions


def cached_episodes(
    cache: str | Path | None,
    env_cfg: EnvConfig,
    seeds: Sequence[int],
    explorer_seed: int,
    desc: str = "collect",
    visibility: bool = False,
    object_maps: bool = False,
) -> Episodes:
    """:func:`collect_episodes`, kept in (and read back from) an ``.npz`` file under ``cache`` when one is given.

    The file is named by a hash of what fixes the episodes (the room config, the seeds, the explorer's seed,
    ``visibility``), so a changed room or seed list collects afresh; objects are stored as JSON (no pickle).
    The episodes are deterministic given these, so a cached set equals a collected one."""
    if cache is None:
        return collect_episodes(env_cfg, seeds, explorer_seed, desc, visibility, object_maps)
    key = [env_cfg.to_dict(), [int(s) for s in seeds], int(explorer_seed), bool(visibility)]
    key = json.dumps(key + ([True] if object_maps else []))  # files written before object maps keep their name
    path = Path(cache) / f"episodes-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            objects = [
                [ObjectSpec(**{**o, "position": tuple(o["position"])}) for o in room]
                for room in json.loads(str(z["objects"]))
            ]
            return Episodes(
                z["frames"],
                z["prev_action"],
                z["prev_reward"],
                objects,
                [int(s) for s in z["seeds"]],
                z["returns"],
                z["seen_step"] if "seen_step" in z else None,
                z["pixels"] if "pixels" in z else None,
                z["object_slots"] if "object_slots" in z else None,
            )
    episodes = collect_episodes(env_cfg, seeds, explorer_seed, desc, visibility, object_maps)
    arrays = {
        "frames": episodes.frames,
        "prev_action": episodes.prev_action,
        "prev_reward": episodes.prev_reward,
        "seeds": np.asarray(episodes.seeds, np.int64),
        "returns": episodes.returns,
        "objects": np.asarray(json.dumps([[asdict(o) for o in room] for room in episodes.objects])),
    }
    if episodes.seen_step is not None and episodes.pixels is not None:
        arrays |= {"seen_step": episodes.seen_step, "pixels": episodes.pixels}
    if episodes.object_slots is not None:
        arrays["object_slots"] = episodes.object_slots
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".partial.npz")
    np.savez(partial, **arrays)
    partial.replace(path)
    return episodes
