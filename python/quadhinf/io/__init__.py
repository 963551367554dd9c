"""Flight-data input/output: PX4 ULog and ArduPilot DataFlash readers, CSV round trip."""

from quadhinf.io.csv import read_csv, write_csv
from quadhinf.io.dataflash import read_dataflash
from quadhinf.io.ulog import quaternion_to_euler, read_ulog

__all__ = ["quaternion_to_euler", "read_csv", "read_dataflash", "read_ulog", "write_csv"]
