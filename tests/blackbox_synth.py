"""Write synthetic blackbox logs (the Betaflight/Cleanflight format: text headers, then I/P/E frames) whose decoded
values are known: the encoder applies the same predictors the decoder undoes."""

from __future__ import annotations

import struct

import numpy as np

MARKER = b"H Product:Blackbox flight data recorder by Nicholas Sherlock\n"


def uvb(v: int) -> bytes:
    v &= 0xFFFFFFFF
    out = bytearray()
    while v >= 0x80:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


def svb(v: int) -> bytes:
    return uvb(((v << 1) ^ (v >> 31)) & 0xFFFFFFFF)


def tag8_4s16(vals, version: int) -> bytes:
    """All four fields in the 16-bit layout (selector 0xFF): little-endian in data version 1, big in 2."""
    order = "<" if version == 1 else ">"
    return b"\xff" + b"".join(struct.pack(order + "h", int(v)) for v in vals)


def tag2_3s32(vals) -> bytes:
    return b"\xff" + b"".join(struct.pack("<i", int(v)) for v in vals)


def tag8_8svb(vals) -> bytes:
    head = sum(1 << k for k, v in enumerate(vals) if v != 0)
    return bytes([head]) + b"".join(svb(int(v)) for v in vals if v != 0)


def _avg(a: int, b: int) -> int:
    s = a + b
    return s // 2 if s >= 0 else -((-s) // 2)  # C division truncates toward zero


def write_log(t_us: np.ndarray, fields: dict[str, np.ndarray], *, version: int, firmware: dict[str, str],
              i_interval: int = 32, cut: int | None = None) -> bytes:
    """One log: I-frames every ``i_interval`` frames, P-frames between, a sync-beep event after frame 10 and an
    end-of-log event (left out when ``cut`` keeps only the first ``cut`` frames).

    ``fields`` maps name -> int array; layout of the P frame: time straight-line (signed VB); the first four
    ``axis*`` fields previous-predicted in one TAG8_4S16 group; in version 2 ``setpoint[0..2]`` previous-predicted
    in a TAG2_3S32 group and the rest previous-predicted TAG8_8SVB; in version 1 the rest average-2 signed VB."""
    names = list(fields)
    group4 = [n for n in names if n.startswith("axis")][:4]
    group3 = [f"setpoint[{k}]" for k in range(3)] if version == 2 else []
    rest = [n for n in names if n not in group4 and n not in group3]
    order = ["loopIteration", "time", *group4, *group3, *rest]
    n = len(order)
    enc_i = [1, 1] + [0] * (n - 2)
    pred_p = [6, 2] + [1] * len(group4) + [1] * len(group3) + ([1] if version == 2 else [3]) * len(rest)
    enc_p = [9, 0] + [8] * len(group4) + [7] * len(group3) + ([6] if version == 2 else [0]) * len(rest)
    head = [MARKER.decode().strip(), f"H Data version:{version}", f"H I interval:{i_interval}", "H P interval:1/1",
            f"H Field I name:{','.join(order)}", f"H Field I signed:{','.join(['0', '0'] + ['1'] * (n - 2))}",
            f"H Field I predictor:{','.join(['0'] * n)}", f"H Field I encoding:{','.join(map(str, enc_i))}",
            f"H Field P predictor:{','.join(map(str, pred_p))}", f"H Field P encoding:{','.join(map(str, enc_p))}"]
    head += [f"H {k}:{v}" for k, v in firmware.items()]
    out = bytearray(("\n".join(head) + "\n").encode())
    cols = {"loopIteration": np.arange(t_us.size), "time": t_us, **fields}
    frames = t_us.size if cut is None else cut
    prev = prev2 = None
    for k in range(frames):
        row = {nm: int(cols[nm][k]) for nm in order}
        if k % i_interval == 0:
            out += b"I" + b"".join((uvb if e == 1 else svb)(row[nm]) for nm, e in zip(order, enc_i, strict=True))
            prev = prev2 = row
        else:
            out += b"P"
            out += svb(row["time"] - (2 * prev["time"] - prev2["time"]))
            out += tag8_4s16([row[nm] - prev[nm] for nm in group4], version)
            if group3:
                out += tag2_3s32([row[nm] - prev[nm] for nm in group3])
            if version == 2:
                res = [row[nm] - prev[nm] for nm in rest]
                for j in range(0, len(res), 8):
                    chunk = res[j:j + 8]
                    out += svb(chunk[0]) if len(chunk) == 1 else tag8_8svb(chunk)
            else:
                out += b"".join(svb(row[nm] - _avg(prev[nm], prev2[nm])) for nm in rest)
            prev2, prev = prev, row
        if k == 10:
            out += b"E\x00" + uvb(int(t_us[k]))  # sync beep
    if cut is None:
        out += b"E\xffEnd of log\x00"
    return bytes(out)


def flight(n: int = 2000, rate_hz: float = 500.0, seed: int = 0):
    """A rate-mode flight: a stick sweep as setpoint, a lagged noisy gyro, PID terms; integer firmware units."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    sp = np.round(200 * np.sin(2 * np.pi * (0.5 + 0.5 * t) * t)).astype(int)
    gyro = np.zeros(n)
    for k in range(1, n):
        gyro[k] = gyro[k - 1] + (sp[k - 1] - gyro[k - 1]) / (0.03 * rate_hz)
    gyro = np.round(gyro + rng.normal(0, 2, n)).astype(int)
    err = sp - gyro
    t_us = (123_000_000 + np.round(t * 1e6)).astype(int)
    return t_us, sp, gyro, err
