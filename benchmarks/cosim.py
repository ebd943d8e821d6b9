"""Co-simulation cost, measured in one run on this machine.

1. Wall time of the default system (FMUs + SSP + our Jacobi master) against the core's monolithic
   loop with the same coupling (target ratio <= 1.3).
2. Each master's own overhead per macro step on the same ``system.ssp``: its wall time per step
   minus the monolithic loop's (the model work every host has to do), for our master, fmpy's
   ``simulate_ssp`` and libcosim (libcosimpy).  Targets: ours <= 0.5x fmpy's and <= 0.2x libcosim's.
   Every host pays the same pythonfmu bridge (C++ -> Python) per FMI call; it is part of each overhead.
"""

from __future__ import annotations

import argparse
import time

from ftq_fmu.closed_loop import LoopConfig, simulate
from ftq_fmu.systems import build_system


def per_step(fn, n_steps: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n_steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=40.0, help="simulated time of the main comparison")
    ap.add_argument("--t-overhead", type=float, default=5.0, help="simulated time of the master comparison")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    import ftq_fmu

    ssp = build_system("system")
    n = round(a.t_end / 1e-3)
    from ftq_fmu.systems import tuned_differentiator

    gains, method = tuned_differentiator()
    cfg = dict(diff_gains=gains, diff_method=method)
    mono = per_step(lambda: simulate(LoopConfig(t_end=a.t_end, **cfg)), n, a.repeat)
    ours_total = per_step(lambda: ftq_fmu.run(ssp, stop=a.t_end), n, a.repeat)
    loop = []
    per_step(lambda: loop.append(ftq_fmu.run(ssp, stop=a.t_end).wall_time), n, a.repeat)
    ours_loop = min(loop) / n * 1e6
    print(f"monolithic loop (core)         : {mono:8.1f} us/step")
    print(f"co-simulation, whole run       : {ours_total:8.1f} us/step  ratio {ours_total / mono:5.2f} (target <= 1.3)")
    print(f"co-simulation, init + stepping : {ours_loop:8.1f} us/step  ratio {ours_loop / mono:5.2f}")

    m = round(a.t_overhead / 1e-3)
    mono_s = per_step(lambda: simulate(LoopConfig(t_end=a.t_overhead, **cfg)), m, a.repeat)
    ours = per_step(lambda: ftq_fmu.run(ssp, stop=a.t_overhead), m, a.repeat)

    from fmpy.ssp.simulation import simulate_ssp

    fmpy_s = per_step(lambda: simulate_ssp(str(ssp), stop_time=a.t_overhead, step_size=1e-3), m, 1)
    print(f"\nmaster overhead per macro step over {a.t_overhead:g} s (wall/step - monolithic {mono_s:.1f} us):")
    print(f"  ours (fmpy FMU2Slave, Jacobi) : {ours - mono_s:8.1f} us")
    r_fmpy = (ours - mono_s) / (fmpy_s - mono_s)
    print(
        f"  fmpy simulate_ssp             : {fmpy_s - mono_s:8.1f} us   ratio ours/fmpy {r_fmpy:5.2f} (target <= 0.5)"
    )
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

        log_output_level(CosimLogLevel.ERROR)

        def lib():
            ex = CosimExecution.from_ssp_file(str(ssp))
            ex.step(m)

        lib_s = per_step(lib, m, 1)
        r_lib = (ours - mono_s) / (lib_s - mono_s)
        print(f"  libcosim (libcosimpy) : {lib_s - mono_s:8.1f} us   ratio ours/libcosim {r_lib:5.2f} (target <= 0.2)")
    except ImportError:
        print("  libcosim: libcosimpy not installed (pip install -e '.[test]')")


if __name__ == "__main__":
    main()
