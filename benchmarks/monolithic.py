"""Cost of the monolithic closed loop (h = 1 ms, 40 s) and of one differentiator sub-step.

Prints microseconds per macro step of the true-state and estimated-state FL loops, and the cost of
one sub-step of each differentiator method, all measured in this run (best of ``--repeat``).
Target (issue 2): true-state loop <= 60 us per step on the project machine.
"""

from __future__ import annotations

import argparse
import time
import timeit

from ftq_fmu.closed_loop import LoopConfig, simulate
from ftq_fmu.core.differentiator import FixedTimeDifferentiator


def loop_cost(mode: str, t_end: float, repeat: int) -> float:
    cfg = LoopConfig(mode=mode, t_end=t_end, h=1e-3)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(cfg)
        best = min(best, time.perf_counter() - t0)
    return best / cfg.n_steps * 1e6


def substep_cost(method: str, n: int = 5000) -> float:
    d = FixedTimeDifferentiator(z0=[1.0] + [0.0] * 13, method=method, substeps=1)
    y, v = [0.5, 0.2, 0.1, 0.05], [0.0] * 4
    return min(timeit.repeat(lambda: d.step(y, v, 1e-4), number=n, repeat=3)) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--t-end", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    true_us = loop_cost("true", a.t_end, a.repeat)
    est_us = loop_cost("estimated", a.t_end, a.repeat)
    print(f"true-state FL loop      : {true_us:8.1f} us / macro step (target <= 60)")
    print(f"estimated-state FL loop : {est_us:8.1f} us / macro step")
    for method in ("rk4", "implicit_euler"):
        print(f"differentiator sub-step ({method:14s}, 4 channels): {substep_cost(method):6.1f} us")
    print(f"ratio estimated / true  : {est_us / true_us:6.2f}")


if __name__ == "__main__":
    main()
