//! End to end, the hostile pass of FMU archives and caches: the unpack
//! cache verifies what it reuses, cache clean removes only its own entries,
//! model descriptions parse in linear time.

mod common;
