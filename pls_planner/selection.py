"""Subgoal selection on predicted planning time (paper III-D).

- best-effort: among the collision-free candidates with from-start t95 <= t_d, one at random;
  when none fits, the one with the smallest from-start t95;
- goal-oriented: among those with t95 <= t_d, the one with the smallest goal-to-sample t95
  (the most goal-oriented); when none fits, as best-effort;
- random: a collision-free candidate at random (the paper's baseline, no temporal selection);
- total time (beyond the paper): among those with t95 <= t_d, the one with the smallest predicted
  current->candidate plus candidate->goal time (``t95_goal`` carries that sum); when none fits,
  as best-effort.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class Selection(str, Enum):
    BEST_EFFORT = "best_effort"
    GOAL_ORIENTED = "goal_oriented"
    RANDOM = "random"
    TOTAL_TIME = "total_time"


@dataclass(frozen=True)
class Choice:
    """The selected candidate: ``index`` into the batch (-1: none), whether its from-start t95
    fits the budget, and how many candidates were feasible / fitting."""

    index: int
    fits: bool
    n_valid: int
    n_fitting: int

    @property
    def found(self) -> bool:
        return self.index >= 0


def select(mode: Selection, valid: np.ndarray, t95_start: np.ndarray, t95_goal: np.ndarray | None,
           t_d_s: float, rng: np.random.Generator) -> Choice:
    """Pick one candidate. ``valid``: (B,) collision-free mask; ``t95_start``: (B,) predicted
    from-current t95 [s]; ``t95_goal``: (B,) predicted goal-to-sample t95 [s] (goal-oriented
    only); ``t_d_s``: the time budget t_d [s]."""
    valid = np.asarray(valid, dtype=bool)
    t95_start = np.asarray(t95_start, dtype=float)
    idx_valid = np.flatnonzero(valid)
    if idx_valid.size == 0:
        return Choice(-1, False, 0, 0)
    fitting = idx_valid[t95_start[idx_valid] <= t_d_s]
    if mode is Selection.RANDOM:
        k = int(rng.choice(idx_valid))
        return Choice(k, bool(t95_start[k] <= t_d_s), idx_valid.size, fitting.size)
    if fitting.size == 0:
        k = int(idx_valid[np.argmin(t95_start[idx_valid])])
        return Choice(k, False, idx_valid.size, 0)
    if mode is Selection.BEST_EFFORT:
        return Choice(int(rng.choice(fitting)), True, idx_valid.size, fitting.size)
    if t95_goal is None:
        raise ValueError("goal-oriented and total-time selection need the goal-to-sample estimate")
    t95_goal = np.asarray(t95_goal, dtype=float)
    return Choice(int(fitting[np.argmin(t95_goal[fitting])]), True, idx_valid.size, fitting.size)
