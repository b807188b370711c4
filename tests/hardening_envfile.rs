//! End to end, the hostile pass of environment files: names never become
//! paths, non-finite values and absurd sizes refused with a message.

mod common;
