"""Flight-data input/output: PX4 ULog, ArduPilot DataFlash and Betaflight blackbox readers, CSV round trip.

``open_log(path)`` parses a log once and cuts experiments for any axis, loop (``signal="angle"|"rate"|
"actuator"``) and window; ``find_excitation`` finds the windows worth identifying from.
"""

from quadhinf.io._common import LogWarning
from quadhinf.io.blackbox import read_blackbox
from quadhinf.io.csv import read_csv, write_csv
from quadhinf.io.dataflash import read_dataflash
from quadhinf.io.excitation import find_excitation
from quadhinf.io.log import Log, open_log
from quadhinf.io.ulog import quaternion_to_euler, read_ulog

__all__ = ["Log", "LogWarning", "find_excitation", "open_log", "quaternion_to_euler", "read_blackbox", "read_csv",
           "read_dataflash", "read_ulog", "write_csv"]
