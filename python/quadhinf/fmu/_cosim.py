"""A fixed-step co-simulation master (fmpy ``FMU2Slave``) closing the loop of a plant FMU and a controller FMU."""

from __future__ import annotations

import math
import pathlib
import shutil
import sys
import tempfile

import numpy as np

from quadhinf._validate import as_samples, require_memory
from quadhinf.fmu._library import check_library


class _Slave:
    def __init__(self, path, role: str, names: tuple[str, ...], workdir: pathlib.Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        if not isinstance(path, (str, pathlib.PurePath)):
            raise TypeError(f"{role}_fmu must be a path, got {type(path).__name__}")
        if not pathlib.Path(path).is_file():
            raise ValueError(f"{role}_fmu {str(path)!r} is not a file")
        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise ValueError(f"{role}_fmu has no co-simulation interface")
        variables = {v.name: v for v in self.md.modelVariables}
        missing = [n for n in names if n not in variables]
        if missing:
            raise ValueError(f"{role}_fmu lacks variable(s) {missing}: is it a quadhinf {role} FMU?")
        self.vr = {n: variables[n].valueReference for n in names}
        self.feedthrough = any(u.dependencies for u in self.md.outputs)
        unzipped = extract(str(path), unzipdir=str(workdir / role))
        check_library(pathlib.Path(unzipped), self.md.coSimulation.modelIdentifier, role)
        self.role = role
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipped,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=role)
        self.alive = False

    def start(self, stop_time: float) -> None:
        self.fmu.instantiate()
        self.alive = True
        self.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except Exception as exc:  # fmpy's FMICallException: say which FMU failed, where
            raise RuntimeError(f"the {self.role} FMU failed its step at t = {t:g} s (step {h:g} s): {exc}") from exc

    def close(self, *, quiet: bool = False) -> None:
        """Terminate and free the instance; ``quiet`` (an error is already on its way) keeps a failing
        fmi2Terminate from hiding it."""
        if self.alive:
            self.alive = False
            try:
                self.fmu.terminate()
            except Exception:
                if not quiet:
                    raise
            finally:
                self.fmu.freeInstance()


def cosimulate(
    controller_fmu,
    plant_fmu,
    *,
    horizon: float = 2.0,
    step_size: float | None = None,
    reference=1.0,
    disturbance=0.0,
) -> dict[str, np.ndarray]:
    """Closed-loop co-simulation of a controller FMU and a plant FMU with a fixed communication step.

    At each communication point t_k the master reads the plant's ``angle`` y_k, gives the controller
    ``reference`` r_k and ``measurement`` y_k, reads its ``command`` u_k, gives the plant ``command`` u_k and
    ``disturbance`` d_k, then steps both FMUs to t_k + h (inputs held over the step).

    Parameters
    ----------
    controller_fmu, plant_fmu : str or pathlib.Path
        FMUs written by ``export_controller`` and ``export_plant`` (or any with the same variable names).
    horizon : float
        Simulated time (s); ``round(horizon / h)`` steps.
    step_size : float, optional
        Communication step h (s); default the controller's DefaultExperiment stepSize (its tick).
    reference, disturbance : float or array
        Reference angle and disturbance (rad), a constant or one value per step.

    Returns
    -------
    dict of arrays ``t`` (s), ``r``, ``y``, ``u``, ``d`` with one entry per step (t_0 = 0 ... t_{n-1}).
    """
    workdir = pathlib.Path(tempfile.mkdtemp(prefix="quadhinf-cosim-"))
    ctrl = plant = None
    try:
        ctrl = _Slave(controller_fmu, "controller", ("reference", "measurement", "command"), workdir)
        plant = _Slave(plant_fmu, "plant", ("command", "disturbance", "angle"), workdir)
        if ctrl.feedthrough and plant.feedthrough:
            raise ValueError("both FMUs have direct feedthrough: the loop is algebraic and this master cannot "
                             "solve it")
        if step_size is None:
            exp = ctrl.md.defaultExperiment
            step_size = exp.stepSize if exp is not None and exp.stepSize is not None else 1e-3
        h = float(step_size)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"step_size must be positive and finite (s), got {step_size}")
        horizon = float(horizon)
        if not (math.isfinite(horizon) and horizon >= h):
            raise ValueError(f"horizon must be finite and at least one step ({h} s), got {horizon}")
        n = int(round(horizon / h))
        require_memory("horizon", horizon, n * 5 * 8.0, f"{n} co-simulation steps of {h:g} s")
        r = as_samples("reference", reference, n)
        d = as_samples("disturbance", disturbance, n)
        y = np.empty(n)
        u = np.empty(n)
        ctrl.start(n * h)
        plant.start(n * h)
        c, p = ctrl.fmu, plant.fmu
        c_in, c_out = [ctrl.vr["reference"], ctrl.vr["measurement"]], [ctrl.vr["command"]]
        p_in, p_out = [plant.vr["command"], plant.vr["disturbance"]], [plant.vr["angle"]]
        # With feedthrough in the controller, the plant's output must be read first (it is strictly proper).
        for k in range(n):
            t = k * h
            if plant.feedthrough:
                u[k] = c.getReal(c_out)[0]
                p.setReal(p_in, [u[k], d[k]])
                y[k] = p.getReal(p_out)[0]
                c.setReal(c_in, [r[k], y[k]])
            else:
                y[k] = p.getReal(p_out)[0]
                c.setReal(c_in, [r[k], y[k]])
                u[k] = c.getReal(c_out)[0]
                p.setReal(p_in, [u[k], d[k]])
            ctrl.step(t, h)
            plant.step(t, h)
        return {"t": np.arange(n) * h, "r": r, "y": y, "u": u, "d": d}
    finally:
        failing = sys.exc_info()[1] is not None
        for s in (ctrl, plant):
            if s is not None:
                s.close(quiet=failing)
        shutil.rmtree(workdir, ignore_errors=True)
