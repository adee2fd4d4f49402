"""Draw docs/dmcr_frames.png: what the agent sees in env=dmcr/<task> across resets (64×64 frames).

Run from the repository root: ``python docs/make_dmcr_frames.py``. Each row is one task, each column
one reset of the same env (seed = row index), shown after 10 steps of zero action.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from frame_grid import show_frame

from hd.envs.dmcr import DMCREnv

TASKS = ("cheetah_run", "walker_run", "cartpole_balance", "quadruped_run", "reacher_easy", "finger_spin")
RESETS = 6
OUT = Path(__file__).resolve().parent / "dmcr_frames.png"


def main() -> None:
    figure, axes = plt.subplots(len(TASKS), RESETS, figsize=(1.6 * RESETS, 1.7 * len(TASKS)))
    for row, task in enumerate(TASKS):
        env = DMCREnv(task, seed=row)
        for column in range(RESETS):
            env.reset()
            for _ in range(10):
                obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
            label = task if column == 0 else None
            title = f"reset {column + 1}" if row == 0 else None
            show_frame(axes[row, column], obs["image"], label, title, size=9)
        env.close()
    figure.suptitle(
        "env=dmcr/<task>: seven visual factors drawn afresh at every reset (64×64 frames)", fontsize=10
    )
    figure.tight_layout()
    figure.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
