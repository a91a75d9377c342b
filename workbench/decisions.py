"""What an operator does with a part: grasp it, test it with one pull, or reject it.

The three-way decision reads the prediction interval against the gripper's success threshold on C_combined:
`grasp` when the interval's lower end reaches it, `reject` when its upper end stays below it (or the gate closed),
`test` when the interval straddles it, so one test pull settles the part. Without an interval the point value
decides between `grasp` and `reject`.
"""

from __future__ import annotations

GRASP, TEST, REJECT = "grasp", "test", "reject"
DECISIONS = (GRASP, TEST, REJECT)


def decide(c: float | None, interval, threshold_c: float, gated: bool = False) -> str | None:
    """The decision for one prediction; None when there is no C to decide on."""
    if c is None:
        return None
    if gated:
        return REJECT
    low, high = (interval if interval is not None else (c, c))
    if low >= threshold_c:
        return GRASP
    if high < threshold_c:
        return REJECT
    return TEST
