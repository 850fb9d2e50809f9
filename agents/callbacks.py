"""SB3 callbacks of the training script."""

from __future__ import annotations

import time

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback

__all__ = ["TimedEvalCallback"]


class TimedEvalCallback(EvalCallback):
    """SB3's EvalCallback that also keeps when each evaluation started, as Unix
    seconds, in ``evaluations.npz`` (``wall_clock``, one per row of ``timesteps``),
    so the learning curve can put the evaluations on the wall-time axis of the
    Monitor files (whose header holds their own ``t_start``)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.evaluations_wall_clock: list[float] = []

    def _on_step(self) -> bool:
        due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        started = time.time()
        keep_going = super()._on_step()
        if due:
            self.evaluations_wall_clock.append(started)
            if self.log_path is not None:  # add the column to the file SB3 just wrote
                with np.load(self.log_path + ".npz") as data:
                    arrays = dict(data)
                arrays["wall_clock"] = np.array(self.evaluations_wall_clock)
                np.savez(self.log_path, **arrays)
        return keep_going
