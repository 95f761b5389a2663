"""A moving-square toy dataset with the DataModule's batch keys, for LAM tests and benchmarks.

Each demo: a coloured square on a plain background, moved by piecewise-constant actions drawn from a
few true actions (left, right, up, down, stay), each held for a random number of steps. Action
vectors are 7-d like single-arm OSC deltas: (dx, dy, 0, 0, 0, 0, gripper). The second camera
("eye_in_hand") is a mirrored view with another background. Optionally a distractor square wanders
independently of the actions (task-irrelevant motion).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], np.float32)  # left, right, up, down, stay
COLOURS = np.array([[230, 60, 50], [50, 200, 80], [60, 90, 230], [230, 200, 40]], np.uint8)
COLOUR_NAMES = ("red", "green", "blue", "yellow")


class MovingSquareDataset(Dataset):
    def __init__(self, num_demos: int = 8, episode_len: int = 40, image_size: int = 32, frame_gap: int = 4,
                 chunk: int | None = None, num_tasks: int = 2, speed: float | None = None,
                 min_hold: int = 3, max_hold: int = 8, distractor: bool = False, seed: int = 0):
        if episode_len <= frame_gap:
            raise ValueError(f"episode_len={episode_len} must exceed frame_gap={frame_gap}")
        if not 1 <= num_tasks <= len(COLOURS):
            raise ValueError(f"num_tasks must be in [1, {len(COLOURS)}], got {num_tasks}")
        self.num_demos, self.T, self.S = num_demos, episode_len, image_size
        self.k, self.chunk = frame_gap, chunk or frame_gap
        self.num_tasks = num_tasks
        rng = np.random.default_rng(seed)
        side = max(3, image_size // 6)
        speed = float(speed if speed is not None else max(1, image_size // 32))
        frames = np.empty((num_demos, episode_len, 2, 3, image_size, image_size), np.uint8)
        actions = np.zeros((num_demos, episode_len, 7), np.float32)
        positions = np.zeros((num_demos, episode_len, 2), np.float32)
        for d in range(num_demos):
            task = d % num_tasks
            pos = rng.uniform(side, image_size - 2 * side, size=2)
            other = rng.uniform(side, image_size - 2 * side, size=2)
            move, hold = 4, 0
            for t in range(episode_len):
                if hold == 0:
                    move, hold = int(rng.integers(len(MOVES))), int(rng.integers(min_hold, max_hold + 1))
                step = MOVES[move] * speed
                nxt = pos + step
                if (nxt < 0).any() or (nxt > image_size - side).any():  # bounce instead of leaving the frame
                    move = {0: 1, 1: 0, 2: 3, 3: 2, 4: 4}[move]
                    step = MOVES[move] * speed
                frames[d, t] = self._render(pos, other if distractor else None, task, side)
                positions[d, t] = pos
                actions[d, t] = [step[0] / speed, step[1] / speed, 0, 0, 0, 0, 1.0 if task % 2 else -1.0]
                pos = np.clip(pos + step, 0, image_size - side)
                hold -= 1
                if distractor:
                    other = np.clip(other + rng.normal(0, speed, size=2), 0, image_size - side)
        self.frames = torch.from_numpy(frames)
        self.actions = torch.from_numpy(actions)
        self.positions = torch.from_numpy(positions)

    def _render(self, pos, other, task, side):
        s = self.S
        img = np.empty((2, 3, s, s), np.uint8)
        img[0] = np.array([40, 40, 40], np.uint8)[:, None, None]
        img[1] = np.array([90, 70, 50], np.uint8)[:, None, None]
        x, y = int(round(pos[0])), int(round(pos[1]))
        img[0, :, y:y + side, x:x + side] = COLOURS[task][:, None, None]
        img[1, :, y:y + side, s - x - side:s - x] = COLOURS[task][:, None, None]  # mirrored camera
        if other is not None:
            ox, oy = int(round(other[0])), int(round(other[1]))
            img[:, :, oy:oy + side, ox:ox + side] = 200
        return img

    def __len__(self) -> int:
        return self.num_demos * self.T

    def __getitem__(self, i: int) -> dict:
        d, t = divmod(int(i), self.T)
        tk = t + self.k
        steps = np.minimum(np.arange(t, t + self.chunk), self.T - 1)
        task = d % self.num_tasks
        return {
            "demo": f"Toy/demo_{d}",
            "t": torch.tensor(t, dtype=torch.int64),
            "task_id": torch.tensor(task, dtype=torch.int64),
            "instruction": f"move the {COLOUR_NAMES[task]} square",
            "images": self.frames[d, t],
            "future_images": self.frames[d, min(tk, self.T - 1)],
            "future_valid": torch.tensor(tk <= self.T - 1),
            "proprio": torch.cat([self.positions[d, t] / self.S, torch.zeros(7)]),
            "actions": self.actions[d, steps],
            "action_mask": torch.from_numpy(np.arange(t, t + self.chunk) <= self.T - 1),
        }
