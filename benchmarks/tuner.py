"""Wall time of the LMI tuner for m = 4 and m = 2 (mu = 0.02, alpha = 40), final dense check included.

Target (issue 3): <= 30 s each on this machine.  Prints the time, the grids, the margin and the gains.
"""

from __future__ import annotations

import time

from ftq_fmu.tuning.tuner import tune


def main() -> None:
    for m in (4, 2):
        t0 = time.perf_counter()
        r = tune(m=m, mu=0.02, alpha=40.0)
        wall = time.perf_counter() - t0
        print(
            f"m={m}: {wall:6.1f} s wall (target <= 30 s, ratio {wall / 30.0:4.2f}); {r.solve_points} solve points, "
            f"check grid {r.check_grid} x2 pieces; check margin {r.margin:.3g}; T_max {r.T_max:.3f} s; "
            f"L = {[float(f'{v:.4g}') for v in r.L]}; noise: RMS of the top estimate {r.noise_rms:.4g} "
            f"(target <= 110 m/s^3 for m = 4, ratio {r.noise_rms / 110.0:.2f})"
        )


if __name__ == "__main__":
    main()
