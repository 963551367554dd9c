"""Write small synthetic ArduPilot DataFlash logs, FMT messages first, in the layouts of several eras."""

from __future__ import annotations

import struct

import numpy as np

_PACK = {"b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "d": "d", "n": "4s", "N": "16s",
         "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "M": "B", "q": "q", "Q": "Q"}
_SCALE = {"c": 100, "C": 100, "e": 100, "E": 100, "L": 1e7}


class DataFlashWriter:
    """``define(type, name, fmt, columns)`` then ``write(name, *values)`` (values in the logged unit: degrees for
    'c' columns are multiplied by 100 here); ``bytes()`` is the log."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.types: dict[str, tuple[int, str]] = {}
        self.define(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")

    def define(self, typ: int, name: str, fmt: str, columns: str) -> None:
        length = 3 + struct.calcsize("<" + "".join(_PACK[c] for c in fmt))
        self.types[name] = (typ, fmt)
        self.chunks.append(b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(),
                                                         columns.encode()))

    def write(self, name: str, *values) -> None:
        typ, fmt = self.types[name]
        vals = []
        for c, v in zip(fmt, values, strict=True):
            if _PACK[c].endswith("s"):
                vals.append(v.encode() if isinstance(v, str) else v)
            elif c in _SCALE:
                vals.append(int(round(v * _SCALE[c])))
            elif c in "fd":
                vals.append(float(v))
            else:
                vals.append(int(v))
        self.chunks.append(b"\xa3\x95" + bytes([typ]) + struct.pack("<" + "".join(_PACK[c] for c in fmt), *vals))

    def bytes(self) -> bytes:
        return b"".join(self.chunks)


def manoeuvre(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A roll setpoint (deg) with stick doublets and a sweep from 20 s on, and a first-order lagged response."""
    sp = np.where(t > 20, 10 * np.sin(2 * np.pi * (0.2 + 0.05 * (t - 20)) * (t - 20)), 0.0)
    y = np.zeros_like(sp)
    for k in range(1, t.size):
        y[k] = y[k - 1] + (t[k] - t[k - 1]) / 0.15 * (sp[k - 1] - y[k - 1])
    return sp, y


def copter32_log(duration: float = 40.0, rate_hz: float = 25.0) -> tuple[bytes, np.ndarray, np.ndarray]:
    """An ArduCopter 3.2-era log: TimeMS (ms) stamps, centidegree ATT columns, PARM without a time column,
    the old RATE_RLL_P / STB_RLL_P parameter names, no RATE message."""
    w = DataFlashWriter()
    w.define(129, "PARM", "Nf", "Name,Value")
    w.define(130, "MSG", "Z", "Message")
    w.define(131, "ATT", "IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw")
    w.write("MSG", "ArduCopter V3.2.1 (36b405fb)")
    for name, value in (("RATE_RLL_P", 0.15), ("STB_RLL_P", 4.5), ("RATE_PIT_P", 0.14), ("STB_PIT_P", 4.4)):
        w.write("PARM", name, value)
    t = 5.0 + np.arange(int(duration * rate_hz)) / rate_hz
    sp, y = manoeuvre(t - 5.0)
    for k in range(t.size):
        w.write("ATT", int(round(t[k] * 1000)), sp[k], y[k], -sp[k], -y[k], 0, 0, 0, 0)
    return w.bytes(), t - t[0], np.radians(sp)


def copter4_log(duration: float = 40.0, rate_hz: float = 50.0, sysid: tuple[float, float] | None = (20.0, 35.0)):
    """An ArduCopter 4.x-era log: TimeUS stamps, float ATT/RATE, PIDR with Tar/Act, an IMU message with an
    instance column (marked '#' in FMTU), SystemID SIDS/SIDD messages over ``sysid`` (s)."""
    w = DataFlashWriter()
    w.define(129, "PARM", "QNf", "TimeUS,Name,Value")
    w.define(130, "MSG", "QZ", "TimeUS,Message")
    w.define(131, "ATT", "QffffffHH", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw")
    w.define(132, "RATE", "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut")
    w.define(133, "PIDR", "QffffffffffB", "TimeUS,Tar,Act,Err,P,I,D,FF,Dmod,SRate,Flags,Limit")
    w.define(134, "IMU", "QBfff", "TimeUS,I,GyrX,GyrY,GyrZ")
    w.define(135, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
    w.define(136, "SIDS", "QBfffffff", "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout")
    w.define(137, "SIDD", "Qffffffff", "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay")
    w.write("FMTU", 0, 134, "s#EEE", "F----")
    w.write("MSG", 1000, "ArduCopter V4.3.7 (abc12345)")
    for name, value in (("ATC_RAT_RLL_P", 0.135), ("ATC_ANG_RLL_P", 4.5), ("SCHED_LOOP_RATE", 400)):
        w.write("PARM", 2000, name, value)
    t = 5.0 + np.arange(int(duration * rate_hz)) / rate_hz
    sp, y = manoeuvre(t - 5.0)
    rdes = np.gradient(sp, t) + 4.5 * (sp - y)
    rate = np.gradient(y, t)
    for k in range(t.size):
        us = int(round(t[k] * 1e6))
        w.write("ATT", us, sp[k], y[k], 0, 0, 0, 0, 0, 0)
        w.write("RATE", us, rdes[k], rate[k], 0.01 * rdes[k], 0, 0, 0, 0, 0, 0, 0, 0, 0)
        w.write("PIDR", us, rdes[k], rate[k], 0, 0.01 * rdes[k], 0, 0, 0, 0, 0, 0, 0)
        for inst in (0, 1):
            w.write("IMU", us, inst, np.radians(rate[k]) + inst, 0, 0)
        if sysid is not None and sysid[0] <= t[k] - 5.0 <= sysid[1]:
            if abs(t[k] - 5.0 - sysid[0]) < 0.5 / rate_hz:
                w.write("SIDS", us, 1, 10, 0.1, 5, 15, 1, 1, 1)
            w.write("SIDD", us, t[k] - 5.0 - sysid[0], sp[k], 0.1, 0, 0, 0, 0, 0)
    return w.bytes(), t - t[0], np.radians(sp)
