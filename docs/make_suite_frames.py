"""Draw docs/suite_frames.png: what the agent sees in one task of every runnable suite (64×64 frames).

Run from the repository root: ``python docs/make_suite_frames.py``. Each row is one ``env=`` option built
exactly as ``hd train`` builds it (its suite config through :func:`hd.envs.make_env`), each column a
later step of one episode under random actions, one env worker process per row.
"""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from frame_grid import show_frame

from hd.config import compose
from hd.envs import make_env
from hd.envs.workers import EnvWorkers
from hd.train import env_dict

ENVS = ("dmc/walker_walk", "dmcr/walker_walk", "metaworld/lever_pull", "atari100k/pong", "crafter/reward")
STEPS = (0, 20, 40, 60, 80, 100)
OUT = Path(__file__).resolve().parent / "suite_frames.png"


def main() -> None:
    figure, axes = plt.subplots(len(ENVS), len(STEPS), figsize=(1.6 * len(STEPS), 1.75 * len(ENVS)))
    rng = np.random.default_rng(0)
    for row, option in enumerate(ENVS):
        cfg = compose([f"env={option}"])
        with EnvWorkers(functools.partial(make_env, env_dict(cfg)), [row]) as envs:
            obs = envs.reset()
            for step in range(STEPS[-1] + 1):
                if step in STEPS:
                    label = option if step == 0 else None
                    title = f"agent step {step}" if row == 0 else None
                    show_frame(axes[row, STEPS.index(step)], obs["image"][0], label, title, size=8)
                space = envs.action_space
                if hasattr(space, "n"):
                    action = rng.integers(0, int(space.n), (1,))
                else:
                    action = rng.uniform(-1, 1, (1, *space.shape)).astype(np.float32)
                obs, _ = envs.step(action)
    figure.suptitle("env=<suite>/<task>: 64×64 observations under random actions", fontsize=10)
    figure.tight_layout()
    figure.savefig(OUT, dpi=110)


if __name__ == "__main__":
    main()
