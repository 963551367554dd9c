"""Autopilot firmwares' attitude controllers as linear models, their parameter files, replay and retuning.

One module per firmware (``ardupilot``, ``px4``, ``betaflight``), each with ``controller(params, axis)`` ->
:class:`FirmwareController` (the controller as it runs, from its own parameters, units and scalings exact) and
``params_from_gains(ctrl, gains)`` (SI gains back to the firmware's parameters). ``paramfile`` writes the
firmware's own parameter file format.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import ModuleType

from quadhinf.autopilot import ardupilot, betaflight, px4
from quadhinf.autopilot.model import FirmwareController, TwoDof

FIRMWARES: dict[str, ModuleType] = {"ardupilot": ardupilot, "px4": px4, "betaflight": betaflight}

# io's meta["firmware"]["name"] spellings -> the module here
_ALIASES = {"ardupilot": "ardupilot", "arducopter": "ardupilot", "apm": "ardupilot", "px4": "px4",
            "betaflight": "betaflight", "cleanflight": "betaflight", "inav": "betaflight"}


def firmware_module(name: str) -> ModuleType:
    """The module of firmware ``name`` ("ardupilot", "px4", "betaflight"; case-insensitive, common aliases)."""
    if not isinstance(name, str):
        raise TypeError(f"firmware must be a string, got {type(name).__name__}")
    key = _ALIASES.get(name.strip().lower())
    if key is None:
        for alias, k in _ALIASES.items():
            if alias in name.lower():
                key = k
                break
    if key is None:
        raise ValueError(f"firmware must be one of {sorted(FIRMWARES)}, got {name!r}")
    return FIRMWARES[key]


def detect(params: Mapping[str, object]) -> str:
    """The firmware a parameter set belongs to, from its names."""
    if any(k.startswith(("ATC_RAT_", "RATE_RLL_", "STB_RLL_")) for k in params):
        return "ardupilot"
    if any(k.startswith("MC_ROLLRATE_") for k in params):
        return "px4"
    if "rollPID" in params or "p_roll" in params:
        return "betaflight"
    raise ValueError("cannot tell the firmware from params: no ArduPilot, PX4 or Betaflight rate gains in it")


def controller(params: Mapping[str, object], axis: str, *, firmware: str = "auto", **kwargs) -> FirmwareController:
    """The firmware's roll/pitch controller from its parameters; ``firmware="auto"`` detects it from the names."""
    name = detect(params) if firmware == "auto" else firmware
    return firmware_module(name).controller(params, axis, **kwargs)


def params_from_gains(ctrl: FirmwareController, gains: Mapping[str, float]) -> dict[str, float]:
    """The firmware parameters realising SI ``gains`` for ``ctrl``'s firmware and era."""
    return firmware_module(ctrl.firmware).params_from_gains(ctrl, gains)


__all__ = ["FIRMWARES", "FirmwareController", "TwoDof", "ardupilot", "betaflight", "controller", "detect",
           "firmware_module", "params_from_gains", "px4"]
