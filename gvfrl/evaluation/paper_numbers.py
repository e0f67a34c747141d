"""The appendix's printed closed-loop numbers (Jackal), for side-by-side tables.

Reward per second from Tables IV (GVF-BCQ vs E2E-BCQ, rectangle at 0.4 m/s), VI (damaged
markings, 0.4 m/s CCW) and VIII (GVF-BCQ vs MPC, every test road). Keyed by
(method label, road, max speed m/s, direction) with our road names (rectangle_round is the
paper's rectangle test road; "-D" the damaged variant). The paper ran one policy, once per cell.
"""

from __future__ import annotations

__all__ = ["PAPER_REWARD_PER_S", "paper_reward"]

PAPER_REWARD_PER_S: dict[tuple[str, str, float, str], float] = {
    # Table IV
    ("GVF-BCQ", "rectangle_round", 0.4, "ccw"): 2.6835,
    ("E2E-BCQ", "rectangle_round", 0.4, "ccw"): 1.2578,
    ("GVF-BCQ", "rectangle_round", 0.4, "cw"): 2.2915,
    ("E2E-BCQ", "rectangle_round", 0.4, "cw"): -0.1302,
    # Table VI
    ("GVF-BCQ", "rectangle_round-D", 0.4, "ccw"): 2.7407,
    ("GVF-BCQ", "oval", 0.4, "ccw"): 2.4046,
    ("GVF-BCQ", "oval-D", 0.4, "ccw"): 2.0728,
    ("GVF-BCQ", "complex", 0.4, "ccw"): 2.3501,
    ("GVF-BCQ", "complex-D", 0.4, "ccw"): 2.1059,
    # Table VIII (GVF-BCQ rows not already above, and MPC)
    ("GVF-BCQ", "rectangle_round", 0.25, "ccw"): 2.1442,
    ("GVF-BCQ", "oval", 0.4, "cw"): 2.4848,
    ("GVF-BCQ", "oval", 0.25, "ccw"): 1.5112,
    ("GVF-BCQ", "complex", 0.4, "cw"): 2.3182,
    ("GVF-BCQ", "complex", 0.25, "ccw"): 1.9326,
    ("MPC", "rectangle_round", 0.4, "ccw"): 0.9700,
    ("MPC", "rectangle_round", 0.4, "cw"): 0.1282,
    ("MPC", "rectangle_round", 0.25, "ccw"): 1.1971,
    ("MPC", "oval", 0.4, "ccw"): 0.8928,
    ("MPC", "oval", 0.4, "cw"): -0.7168,
    ("MPC", "oval", 0.25, "ccw"): 0.0225,
    ("MPC", "complex", 0.4, "ccw"): 0.7172,
    ("MPC", "complex", 0.4, "cw"): 0.4324,
    ("MPC", "complex", 0.25, "ccw"): 1.1559,
}


def paper_reward(method: str, road: str, max_speed: float, direction: str) -> float | None:
    """The printed reward per second, or None where the paper prints none."""
    return PAPER_REWARD_PER_S.get((method, road, round(float(max_speed), 2), direction))
