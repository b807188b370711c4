//! End to end, the hostile pass of run directories and output files: tclrl
//! removes and replaces only what it wrote.

mod common;
