"""The supervision core: restart decisions for one child, with backoff and a budget. Pure: no
processes, no clock (time comes in as arguments)."""

from __future__ import annotations

from dataclasses import dataclass

from aquabev.stack import ProcessEntry


@dataclass
class ChildPlan:
    """What the launcher should do after a child exited."""

    restart: bool
    delay_s: float = 0.0
    exhausted: bool = False  # the budget is spent: report and request a mission abort
    reason: str = ""


def after_exit(entry: ProcessEntry, exit_code: int, restarts_so_far: int, stopping: bool) -> ChildPlan:
    if stopping:
        return ChildPlan(False, reason="stack stopping")
    if entry.restart == "never":
        return ChildPlan(False, reason=f"exited with {exit_code}; restart policy 'never'")
    if entry.restart == "on-failure" and exit_code == 0:
        return ChildPlan(False, reason="exited cleanly")
    if restarts_so_far >= entry.restart_budget:
        return ChildPlan(
            False,
            exhausted=True,
            reason=f"exited with {exit_code} after {restarts_so_far} restarts: restart budget spent",
        )
    delay = min(entry.backoff_s * (2**restarts_so_far), entry.backoff_max_s)
    return ChildPlan(True, delay_s=delay, reason=f"exited with {exit_code}; restart in {delay:.1f} s")
