//! FMI 2.0 co-simulation entry points (see fmu/README.md).
