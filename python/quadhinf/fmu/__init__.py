"""FMI 2.0 co-simulation export of the discrete controller and of the plant.

Both FMUs carry the same compiled library (built from the Rust ``fmu/`` crate and embedded in ``quadhinf._core``),
which reads the model it runs from the FMU's ``resources/model.txt``. No Rust toolchain is needed to export.
"""

from quadhinf.fmu._cosim import cosimulate
from quadhinf.fmu._export import export_controller, export_plant

__all__ = ["cosimulate", "export_controller", "export_plant"]
