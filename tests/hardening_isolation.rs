//! End to end, the hostile pass of FMUs in worker processes: bounded buffers,
//! a worker's death noticed by its pid, fmu validate --run isolated.

mod common;
