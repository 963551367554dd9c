"""Fixtures the FMU tests share (test_fmu_*.py): the controller they export and an exporter of both FMUs."""

from __future__ import annotations

import pytest
from fmu_support import discrete_controller, plant


@pytest.fixture(scope="session")
def K():
    """The paper's pitch controller at 1 kHz (Tustin): the controller the FMU tests export and compare with."""
    return discrete_controller("pitch")


@pytest.fixture(scope="module")
def export_pitch_fmus(tmp_path_factory, K):
    """``export_pitch_fmus(controller_name, plant_name, **controller_kw)``: the pitch controller ``K`` and the
    paper's pitch plant written as FMUs into a fresh directory, as ``{"controller": path, "plant": path}``."""
    from quadhinf.fmu import export_controller, export_plant

    def export(controller_name: str, plant_name: str, **controller_kw):
        d = tmp_path_factory.mktemp("fmus")
        return {
            "controller": export_controller(K, d / f"{controller_name}.fmu", name=controller_name, **controller_kw),
            "plant": export_plant(plant("pitch"), d / f"{plant_name}.fmu", name=plant_name),
        }

    return export
