//! End to end, the hostile pass of the feeder's checks on every backend and
//! size, NaN refused where it is read, Modelica sources that must not export.

mod common;
