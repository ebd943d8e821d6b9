"""Writing an algorithm and an observer for the master, as a newcomer would: each in this one file.

The algorithm steps the components one after another in the order of the SSD's ``ssd:Elements``,
each reading what its predecessors just produced (a Gauss-Seidel sweep in a fixed order).  It is
written against the interfaces only (``FixedStepAlgorithm``: its simulators, the wiring's links,
the stores; ``do_step(t)`` returns the step taken), and must give the built-in Gauss-Seidel's
results with the same order, bit for bit.  The observer keeps the largest |pitch| seen.
"""

from __future__ import annotations

import numpy as np

from ftq_fmu.systems import REPO, ensure_system
from sspmaster.algorithm import FixedStepAlgorithm, GaussSeidelAlgorithm
from sspmaster.connections import Transfer
from sspmaster.observers import Observer
from sspmaster.run import simulate


class SsdOrder(FixedStepAlgorithm):
    """Components in SSD order, each after the transfers into it."""

    name = "ssd-order"

    def setup(self, simulators, wiring, stores, manipulate, t0, h, n_steps):
        super().setup(simulators, wiring, stores, manipulate, t0, h, n_steps)
        self.order = list(wiring.system.components)  # the SSD's order
        into = {n: {slot for group in wiring.inputs[n].values() for _, slot in group} for n in self.order}
        self.into = {n: Transfer([ln for ln in self.links if ln.target in into[n]]) for n in self.order}

    def do_step(self, t: float) -> float:
        for name in self.order:
            self.into[name].apply(self.stores)
            self.manipulate(t)
            sim = self.simulators[name]
            sim.write_inputs(t)
            sim.do_step(t, self.h)
            sim.read_outputs(t + self.h)
        self.check_finite(t + self.h)
        return self.h


class LargestPitch(Observer):
    def start(self, view):
        self.largest = 0.0

    def observe(self, view, t, force=False):
        self.largest = max(self.largest, abs(view.get("plant.theta")))


def test_a_new_algorithm_and_observer_in_one_file():
    archive = ensure_system(REPO / "system.ssp")
    from sspmaster.ssp.reader import load_system, open_package

    with open_package(archive) as root:
        order = list(load_system(root).components)
    pitch = LargestPitch()
    ours = simulate(archive, stop=3.0, algorithm=SsdOrder(), variables="all", observers=[pitch])
    builtin = simulate(archive, stop=3.0, algorithm=GaussSeidelAlgorithm(order=order), variables="all")
    assert ours.algorithm == "ssd-order"
    for name in ours.results.columns:
        assert np.array_equal(ours[name], builtin[name]), name
    assert pitch.largest == np.max(np.abs(ours["plant.theta"])) > 0
