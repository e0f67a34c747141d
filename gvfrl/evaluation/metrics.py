"""The paper's closed-loop driving metrics (appendix, "Test Results").

For a run of T control steps at ``hz``: reward per second = sum of rewards / (T / hz);
average speed, |alpha|, |beta|; near out of lane = fraction of steps with |alpha| > 0.75;
first-order jerk mean |a_{t+1} - a_t| and second-order jerk
mean |(a_{t+2} - a_{t+1}) - (a_{t+1} - a_t)|, for steering and speed separately.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["RunMetrics", "run_metrics", "NEAR_OUT_OF_LANE"]

NEAR_OUT_OF_LANE = 0.75


@dataclass
class RunMetrics:
    reward_per_s: float
    avg_speed: float
    avg_abs_alpha: float
    avg_abs_beta: float
    near_out_of_lane: float
    jerk1_steer: float
    jerk2_steer: float
    jerk1_speed: float
    jerk2_speed: float
    duration_s: float
    left_lane: bool
    steps: int

    def as_dict(self) -> dict:
        return asdict(self)


def _jerks(a: np.ndarray) -> tuple[float, float]:
    d1 = np.diff(a)
    d2 = np.diff(d1)
    return (float(np.abs(d1).mean()) if len(d1) else 0.0,
            float(np.abs(d2).mean()) if len(d2) else 0.0)


def run_metrics(rewards, speeds, alphas, betas, actions, hz: float = 10.0,
                left_lane: bool = False) -> RunMetrics:
    """Metrics of one run from per-step arrays (actions: (T, 2) [steer, speed])."""
    r = np.asarray(rewards, np.float64)
    T = len(r)
    if T == 0:
        raise ValueError("run_metrics: empty run (0 steps)")
    a = np.asarray(actions, np.float64).reshape(T, 2)
    alpha = np.abs(np.asarray(alphas, np.float64))
    j1s, j2s = _jerks(a[:, 0])
    j1v, j2v = _jerks(a[:, 1])
    return RunMetrics(
        reward_per_s=float(r.sum() / (T / hz)),
        avg_speed=float(np.mean(np.asarray(speeds, np.float64))),
        avg_abs_alpha=float(alpha.mean()),
        avg_abs_beta=float(np.abs(np.asarray(betas, np.float64)).mean()),
        near_out_of_lane=float((alpha > NEAR_OUT_OF_LANE).mean()),
        jerk1_steer=j1s, jerk2_steer=j2s, jerk1_speed=j1v, jerk2_speed=j2v,
        duration_s=T / hz, left_lane=bool(left_lane), steps=T,
    )
