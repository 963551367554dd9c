"""PX4 ULogs for the tests: a real log rewritten into the topic layouts of other PX4 releases (with pyulog's
writer), and logs written from scratch (:class:`ULogWriter`, the ULog file format version 1)."""

from __future__ import annotations

import copy
import struct

import numpy as np
from pyulog import ULog

TOPICS = ["vehicle_attitude_setpoint", "vehicle_attitude", "vehicle_rates_setpoint", "vehicle_angular_velocity",
          "actuator_controls_0"]


def _topic(log: ULog, name: str):
    return next(d for d in log.data_list if d.name == name and d.multi_id == 0)


def _set_fields(log: ULog, data, fields: list[tuple[str, str, np.ndarray]]) -> None:
    """Give topic ``data`` exactly ``fields`` [(type, name, values)] (names like 'xyz[0]' for array items)."""
    data.field_data = [ULog._FieldData(name, typ) for typ, name, _ in fields]
    data.data = {name: np.asarray(values) for _, name, values in fields}
    fmt = copy.copy(log.message_formats[data.name])
    fmt.name = data.name
    fmt.fields = [(typ, 0, name) for typ, name, _ in fields]
    log.message_formats[data.name] = fmt


def _keep(log: ULog, data, drop: tuple[str, ...] = (), add: tuple = ()) -> None:
    fields = [(f.type_str, f.field_name, data.data[f.field_name]) for f in data.field_data
              if f.field_name not in drop and not f.field_name.startswith("_padding")]
    _set_fields(log, data, fields + list(add))


def px4_18_layout(src, dst) -> None:
    """PX4 1.8-like: no vehicle_angular_velocity; body rates as vehicle_attitude.rollspeed/pitchspeed."""
    log = ULog(str(src), TOPICS)
    avel = _topic(log, "vehicle_angular_velocity")
    att = _topic(log, "vehicle_attitude")
    t_att = att.data["timestamp"].astype(float)
    t_av = avel.data["timestamp_sample"].astype(float)
    speeds = [("float", f"{ax}speed", np.interp(t_att, t_av, avel.data[f"xyz[{i}]"]).astype(np.float32))
              for i, ax in enumerate(("roll", "pitch"))]
    _keep(log, att, drop=("timestamp_sample",), add=tuple(speeds))
    log._data_list = [d for d in log.data_list if d.name != "vehicle_angular_velocity"]
    log._message_formats.pop("vehicle_angular_velocity", None)
    log.write_ulog(str(dst))


def px4_114_layout(src, dst) -> None:
    """PX4 1.14-like: attitude setpoint as the quaternion q_d only, vehicle_torque_setpoint instead of
    actuator_controls_0, and a second instance of vehicle_angular_velocity (a spare IMU, offset by 100 rad/s)."""
    log = ULog(str(src), TOPICS)
    _keep(log, _topic(log, "vehicle_attitude_setpoint"), drop=("roll_body", "pitch_body", "yaw_body"))
    act = _topic(log, "actuator_controls_0")
    act.name = "vehicle_torque_setpoint"
    log.message_formats["vehicle_torque_setpoint"] = log.message_formats.pop("actuator_controls_0")
    _set_fields(log, act, [("uint64_t", "timestamp", act.data["timestamp"]),
                           ("uint64_t", "timestamp_sample", act.data["timestamp_sample"])]
                + [("float", f"xyz[{i}]", act.data[f"control[{i}]"]) for i in range(3)])
    avel = _topic(log, "vehicle_angular_velocity")
    spare = copy.copy(avel)
    spare.multi_id = 1
    spare.msg_id = max(d.msg_id for d in log.data_list) + 1
    spare.data = {k: (v + 100 if k.startswith("xyz") else v) for k, v in avel.data.items()}
    log._data_list = [*log.data_list, spare]
    log.write_ulog(str(dst))


_CTYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H", "int16_t": "h",
           "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d", "bool": "?"}


class ULogWriter:
    """A ULog written from scratch: ``info``/``param`` (definitions), ``topic(name, fields)`` with fields as
    ``"type name"`` strings (``"float[3] xyz"``; the first must be ``"uint64_t timestamp"``), then ``data(name,
    *values)`` with arrays flattened in field order; ``bytes()`` is the file."""

    def __init__(self, timestamp_us: int = 0):
        self.definitions: list[bytes] = [self._message(b"B", bytes(16) + bytes(24))]  # flag bits: none set
        self.data_section: list[bytes] = []
        self.topics: dict[str, tuple[int, str]] = {}
        self.header = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", timestamp_us)

    @staticmethod
    def _message(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<H", len(payload)) + kind + payload

    def _key_value(self, kind: bytes, key: str, value: bytes) -> None:
        k = key.encode()
        self.definitions.append(self._message(kind, bytes([len(k)]) + k + value))

    def info(self, key: str, value: str) -> None:
        v = value.encode()
        self._key_value(b"I", f"char[{len(v)}] {key}", v)

    def param(self, name: str, value: float) -> None:
        if isinstance(value, int):
            self._key_value(b"P", f"int32_t {name}", struct.pack("<i", value))
        else:
            self._key_value(b"P", f"float {name}", struct.pack("<f", value))

    def topic(self, name: str, fields: list[str]) -> None:
        if fields[0] != "uint64_t timestamp":
            raise ValueError("a ULog topic's first field is 'uint64_t timestamp'")
        self.definitions.append(self._message(b"F", f"{name}:{';'.join(fields)};".encode()))
        pack = ""
        for f in fields:
            typ, _ = f.split()
            base, _, n = typ.partition("[")
            pack += (n.rstrip("]") if n else "") + _CTYPES[base]
        msg_id = len(self.topics)
        self.topics[name] = (msg_id, "<" + pack)
        self.data_section.append(self._message(b"A", struct.pack("<BH", 0, msg_id) + name.encode()))

    def data(self, name: str, *values) -> None:
        msg_id, pack = self.topics[name]
        self.data_section.append(self._message(b"D", struct.pack("<H", msg_id) + struct.pack(pack, *values)))

    def bytes(self) -> bytes:
        return self.header + b"".join(self.definitions) + b"".join(self.data_section)
