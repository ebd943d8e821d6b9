"""Drive one FMU alone through fmpy's FMU2Slave (independent of the project's master)."""

from __future__ import annotations

import shutil
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


class Driven:
    def __init__(self, fmu_path, params=None, start=0.0):
        self.md = read_model_description(str(fmu_path))
        self.dir = extract(str(fmu_path), tempfile.mkdtemp(prefix="ftq_test_fmu_"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="under_test",
        )
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            setter = {
                "Real": self.fmu.setReal,
                "Integer": self.fmu.setInteger,
                "Boolean": self.fmu.setBoolean,
                "String": self.fmu.setString,
            }[self.type[name]]
            setter([self.vr[name]], [value])

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], list(values))

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def exit_init(self):
        self.fmu.exitInitializationMode()

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


class Driven3(Driven):
    """One FMI 3.0 FMU alone through fmpy's FMU3Slave, with ``Driven``'s interface."""

    def __init__(self, fmu_path, params=None, start=0.0):
        self.md = read_model_description(str(fmu_path))
        self.dir = extract(str(fmu_path), tempfile.mkdtemp(prefix="ftq_test_fmu3_"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU3Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="under_test",
        )
        self.fmu.instantiate()
        self.fmu.enterInitializationMode(startTime=start)
        setters = {"Float64": self.fmu.setFloat64, "Int32": self.fmu.setInt32}
        setters |= {"Boolean": self.fmu.setBoolean, "String": self.fmu.setString}
        for name, value in (params or {}).items():
            setters[self.type[name]]([self.vr[name]], [value])

    def set(self, names, values):
        self.fmu.setFloat64([self.vr[n] for n in names], list(values))

    def get(self, names):
        return self.fmu.getFloat64([self.vr[n] for n in names])
