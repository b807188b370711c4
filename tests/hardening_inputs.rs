//! End to end, the hostile pass of inputs and outputs of the CLI: outputs
//! never replace inputs, inputs are regular files read with a limit, caches
//! hold only what tclrl put there.

mod common;
